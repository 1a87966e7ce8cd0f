"""Builds the FastAPI app. Settings, the database and the backend rule are passed in, never global."""

import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi_offline import FastAPIOffline

from app.api.catalog import ScenarioCatalog
from app.api.events import PlanEventHub
from app.api.limits import BodySizeLimit, RefuseNulInUrl
from app.api.presenters import PlanJsonCache
from app.api.problems import UnexpectedErrors, install_problem_handlers, problem_openapi
from app.api.quotas import PlanQuotas
from app.api.router import api_router
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.storage.db import Database
from app.storage.migrate import head_revision

log = logging.getLogger(__name__)

DESCRIPTION = """\
Natural-language instructions to STL-verified robot trajectories (the T3 Planner method).

Submit a plan with `POST /plans`, then poll `GET /plans/{id}` or follow `GET /plans/{id}/events`.
Every error is `application/problem+json` (RFC 9457). When API keys exist, send one as
`Authorization: Bearer <key>` or `X-API-Key: <key>`; each plan belongs to the key that made it.
"""


def create_app(
    settings: Settings,
    *,
    choose_backend: Callable[[PlanRequest], Backend],
    sandbox_isolation: Callable[[], tuple[str, str | None]],
    database: Database | None = None,
    plan_queued: Callable[[], None] = lambda: None,
) -> FastAPI:
    """The API app. `choose_backend(request)` names the backend a submitted plan runs on or raises
    `app.contracts.PlanRefused` (answered as its problem); `sandbox_isolation()` says how generated
    controllers are isolated here, and a warning when less than bubblewrap (for `/readyz`). The
    composition root passes both. `database` defaults to one built from `settings`, closed at shutdown.
    `plan_queued()` is called (from a thread-pool thread) after each plan is queued: `t3 serve` wakes its
    idle workers with it."""
    owns_database = database is None
    database = database or Database.from_settings(settings)

    event_hub = PlanEventHub(
        database, poll_seconds=settings.events_poll_seconds, max_streams_per_key=settings.max_event_streams_per_key
    )

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        yield
        await event_hub.close()
        if owns_database:
            database.dispose()

    app = FastAPIOffline(  # /docs and /redoc from assets the package ships: they work without internet
        title="T3 planning service",
        version="0.1.0",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.database = database
    app.state.choose_backend = choose_backend
    app.state.plan_queued = plan_queued
    app.state.sandbox_isolation = sandbox_isolation
    app.state.migration_head = head_revision()
    app.state.scenarios = ScenarioCatalog(database, settings)
    app.state.quotas = PlanQuotas(settings)
    app.state.event_hub = event_hub
    app.state.plan_json_cache = PlanJsonCache()
    install_problem_handlers(app)
    app.include_router(api_router)
    problem_openapi(app)
    app.add_middleware(UnexpectedErrors)
    app.add_middleware(BodySizeLimit, max_body_bytes=settings.max_body_bytes)
    app.add_middleware(RefuseNulInUrl)
    return app
