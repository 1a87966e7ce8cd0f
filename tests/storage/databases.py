"""Database fixtures for the storage and worker tests: every test runs on SQLite and on PostgreSQL.

PostgreSQL is the server on 127.0.0.1:5432 (override with T3_TEST_POSTGRES_URL); each test gets a
fresh schema (through `search_path` in the URL, so subprocesses see the same one), dropped afterwards.
"""

import os
import uuid
from collections.abc import Iterator
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pytest
import sqlalchemy as sa

from app.domain import PlanRequest
from app.storage import Database, Plan, upgrade
from tests.utils.migrated import migrated_sqlite_copy

POSTGRES_URL = os.environ.get("T3_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
_postgres_problem: list[str] = []


def _postgres_unavailable() -> str | None:
    if not _postgres_problem:
        try:
            engine = sa.create_engine(POSTGRES_URL, connect_args={"connect_timeout": 3})
            with engine.connect() as connection:
                connection.exec_driver_sql("SELECT 1")
            engine.dispose()
            _postgres_problem.append("")
        except Exception as exc:  # any failure means: not reachable here
            _postgres_problem.append(f"PostgreSQL at {POSTGRES_URL} is unreachable ({type(exc).__name__}: {exc})")
    return _postgres_problem[0] or None


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def database_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:
    """An empty database: a SQLite file in tmp_path, or a fresh PostgreSQL schema."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 't3.sqlite'}"
        return
    problem = _postgres_unavailable()
    if problem:
        pytest.skip(problem)
    schema = f"t3test_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(POSTGRES_URL)
    with admin.begin() as connection:
        connection.exec_driver_sql(f'CREATE SCHEMA "{schema}"')
    try:
        separator = "&" if "?" in POSTGRES_URL else "?"
        yield f"{POSTGRES_URL}{separator}options=-csearch_path%3D{schema}"
    finally:
        with admin.begin() as connection:
            connection.exec_driver_sql(f'DROP SCHEMA "{schema}" CASCADE')
        admin.dispose()


@pytest.fixture
def db(database_url: str) -> Iterator[Database]:
    """A migrated database (Alembic upgrade head, as `t3 migrate` does; SQLite copies a migrated template)."""
    if database_url.startswith("sqlite:///"):
        migrated_sqlite_copy(Path(database_url.removeprefix("sqlite:///")))
    else:
        upgrade(database_url)
    database = Database.from_url(database_url)
    yield database
    database.dispose()


def make_request(instruction: str = "visit the kitchen", scenario: str = "household") -> PlanRequest:
    return PlanRequest(scenario=scenario, instruction=instruction)


def add_plans(db: Database, requests: list[PlanRequest], *, start: datetime | None = None) -> list[str]:
    """Queue plans directly (the API's plans.py does this in the service), oldest first; returns their ids."""
    start = start or datetime.now(timezone.utc) - timedelta(hours=1)
    ids = []
    with db.write() as session:
        for offset, request in enumerate(requests):
            plan = Plan(
                request_hash=uuid.uuid4().hex + uuid.uuid4().hex,
                scenario=request.scenario,
                instruction=request.instruction,
                stl=request.stl,
                request=request.model_dump(mode="json"),
                created_at=start + timedelta(milliseconds=offset),
            )
            session.add(plan)
            session.flush()
            ids.append(plan.id)
    return ids
