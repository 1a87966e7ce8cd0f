"""Fixtures: a migrated SQLite database with stored plans, a started viewer, a protocol-level tab."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.storage import Database
from tests.utils.migrated import migrated_sqlite_copy
from app.viewer import DatabasePlanSource, ViewerServer
from tests.viewer.plans import older, store_chip_plan, store_household_plan
from tests.utils.viewer_tab import ProtocolTab


@pytest.fixture
def db(tmp_path) -> Iterator[Database]:
    url = migrated_sqlite_copy(tmp_path / "t3.sqlite")
    database = Database.from_url(url)
    yield database
    database.dispose()


@pytest.fixture
def stored(db) -> dict[str, str]:
    """An older failed chip plan and a newer succeeded household plan with six attempts."""
    chip = store_chip_plan(db, older(120))
    household = store_household_plan(db, older(60))
    return {"chip": chip, "household": household}


@pytest.fixture
def viewer(db) -> Iterator[ViewerServer]:
    server = ViewerServer(DatabasePlanSource(db), host="127.0.0.1", port=0, poll_seconds=0.2)
    server.start()
    yield server
    server.stop()


@pytest.fixture
def tab(viewer) -> Iterator[ProtocolTab]:
    with ProtocolTab(viewer.port) as connected:
        yield connected
