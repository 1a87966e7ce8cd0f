"""The API app with the composition root's backend rule."""

from __future__ import annotations

import functools
from collections.abc import Callable

from fastapi import FastAPI

from app.api import create_app
from app.composition.backend import api_wording, choose_backend
from app.composition.configuration import Configuration
from app.controller.sandbox import isolation_level
from app.storage import Database


def api_app(
    configuration: Configuration, database: Database | None = None, *, plan_queued: Callable[[], None] = lambda: None
) -> FastAPI:
    """The API for `configuration`; `database` (None: one of its own, closed at shutdown) is shared with the
    replay page by `t3 serve`, which passes `plan_queued` to wake its workers at each queued plan."""
    rule = functools.partial(
        choose_backend, llm=configuration.llm, wording=api_wording(configuration.service.scenarios_dir)
    )
    isolation = functools.partial(isolation_level, configuration.sandbox.bubblewrap)
    return create_app(
        configuration.service, choose_backend=rule, sandbox_isolation=isolation, database=database,
        plan_queued=plan_queued,
    )
