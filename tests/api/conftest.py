"""A real API server per test: uvicorn on a free loopback port, a fresh migrated SQLite database."""

from collections.abc import Iterator
from pathlib import Path

import httpx2
import pytest

from app.core.config import SQLITE_FILE_NAME
from tests.utils.migrated import migrated_sqlite_copy
from tests.storage.databases import database_url, db  # fixtures: SQLite and PostgreSQL
from tests.utils.api_server import CONFIGURED_LLM, LiveServer, fresh_settings, live_server


@pytest.fixture(scope="session")
def migrated_sqlite(tmp_path_factory) -> Path:
    """An empty database at the newest schema, migrated once and copied into each test's data folder."""
    path = tmp_path_factory.mktemp("template") / SQLITE_FILE_NAME
    migrated_sqlite_copy(path)
    return path


@pytest.fixture
def server(tmp_path: Path, migrated_sqlite: Path) -> Iterator[LiveServer]:
    """An API with no LLM configured (plans default to the solver backend)."""
    with live_server(fresh_settings(tmp_path, migrated_sqlite), migrate=False) as live:
        yield live


@pytest.fixture
def llm_server(tmp_path: Path, migrated_sqlite: Path) -> Iterator[LiveServer]:
    """An API whose LLM settings point at an endpoint (nothing is called at submission)."""
    with live_server(fresh_settings(tmp_path, migrated_sqlite), llm_settings=CONFIGURED_LLM, migrate=False) as live:
        yield live


@pytest.fixture
def client(llm_server: LiveServer) -> Iterator[httpx2.Client]:
    with llm_server.client() as http:
        yield http
