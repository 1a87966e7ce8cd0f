"""Engine and session behaviour, service settings, value round trips on both databases."""

import sqlite3
import threading
from datetime import datetime, timezone

import pytest
from sqlalchemy import event, select, text
from sqlalchemy.exc import OperationalError, StatementError

from app.core.config import Settings
from app.storage import Database, Plan, jsonable
from app.storage import db as storage_db
from app.storage.db import SQLITE_BUSY_TIMEOUT_MS, redacted_url
from tests.storage.databases import add_plans, make_request


def test_sqlite_connections_use_wal_busy_timeout_and_foreign_keys(tmp_path):
    db = Database.from_url(f"sqlite:///{tmp_path / 'db' / 't3.sqlite'}")
    with db.read() as session:
        assert session.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert session.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert session.execute(text("PRAGMA busy_timeout")).scalar() == 30000
    db.dispose()


def test_sqlite_write_units_begin_immediate_and_reads_deferred(tmp_path):
    db = Database.from_url(f"sqlite:///{tmp_path / 't3.sqlite'}")
    begins: list[str] = []

    def trace(dbapi_connection, _record) -> None:  # what SQLite itself runs, whoever sends it
        dbapi_connection.set_trace_callback(lambda statement: statement.startswith("BEGIN") and begins.append(statement))

    event.listen(db.engine, "connect", trace)
    with db.write() as session:
        session.execute(text("SELECT 1"))
    with db.read() as session:
        session.execute(text("SELECT 1"))
    assert begins == ["BEGIN IMMEDIATE", "BEGIN DEFERRED"]
    db.dispose()


def test_sqlite_reader_is_not_blocked_by_an_open_write_transaction(tmp_path):
    url = f"sqlite:///{tmp_path / 't3.sqlite'}"
    from app.storage import upgrade

    upgrade(url)
    db = Database.from_url(url)
    add_plans(db, [make_request()])
    holding, release = threading.Event(), threading.Event()

    def hold_write_lock():
        with db.write() as session:
            session.execute(text("UPDATE plans SET stage = 'task'"))
            holding.set()
            release.wait(10)

    writer = threading.Thread(target=hold_write_lock)
    writer.start()
    holding.wait(10)
    try:
        with db.read() as session:  # would wait 30 s (busy_timeout) if reads took the write lock
            assert session.execute(select(Plan.stage)).scalar() is None
    finally:
        release.set()
        writer.join()
    db.dispose()


def test_timestamps_and_infinite_rho_round_trip(db):
    (plan_id,) = add_plans(db, [make_request()])
    with db.write() as session:
        plan = session.get(Plan, plan_id)
        plan.rho = float("-inf")
        plan.started_at = datetime(2026, 1, 2, 3, 4, 5, 678901, tzinfo=timezone.utc)
    with db.read() as session:
        plan = session.get(Plan, plan_id)
    assert plan.rho == float("-inf")
    assert plan.started_at == datetime(2026, 1, 2, 3, 4, 5, 678901, tzinfo=timezone.utc)
    assert plan.created_at.tzinfo is timezone.utc


def test_naive_datetimes_and_bare_infinity_in_json_are_refused(db):
    (plan_id,) = add_plans(db, [make_request()])
    with pytest.raises(StatementError, match="naive datetime"):
        with db.write() as session:
            session.get(Plan, plan_id).started_at = datetime(2026, 1, 1)
    # psycopg serialises JSON itself, so PostgreSQL raises the encoder's ValueError unwrapped.
    with pytest.raises((StatementError, ValueError), match="Out of range float values are not JSON compliant"):
        with db.write() as session:
            session.get(Plan, plan_id).outcome = {"rho": float("inf")}
    with db.write() as session:
        session.get(Plan, plan_id).outcome = jsonable({"rho": float("inf"), "trace": [float("-inf"), 1.0]})
    with db.read() as session:
        assert session.get(Plan, plan_id).outcome == {"rho": "Infinity", "trace": ["-Infinity", 1.0]}


def test_settings_derive_sqlite_url_from_data_dir(monkeypatch, tmp_path):
    monkeypatch.delenv("DATABASE_URL", raising=False)
    monkeypatch.delenv("T3_DATABASE_URL", raising=False)
    monkeypatch.setenv("T3_DATA_DIR", str(tmp_path))
    assert Settings().sqlalchemy_url == f"sqlite:///{tmp_path / 't3.sqlite'}"


def test_settings_read_database_url_and_normalise_the_driver(monkeypatch):
    monkeypatch.delenv("T3_DATABASE_URL", raising=False)
    monkeypatch.setenv("DATABASE_URL", "postgres://t3:secret@db:5432/t3")
    assert Settings().sqlalchemy_url == "postgresql+psycopg://t3:secret@db:5432/t3"
    monkeypatch.setenv("T3_DATABASE_URL", "sqlite:////srv/t3.sqlite")
    assert Settings().sqlalchemy_url == "sqlite:////srv/t3.sqlite"
    assert redacted_url("postgresql+psycopg://t3:secret@db:5432/t3") == "postgresql+psycopg://t3:***@db:5432/t3"


def test_settings_refuse_a_heartbeat_as_long_as_the_lease(monkeypatch):
    monkeypatch.setenv("DATABASE_URL", "postgresql+psycopg://t3:secret@db/t3")
    with pytest.raises(ValueError, match=r"T3_HEARTBEAT_SECONDS \(10.0\) must be shorter than T3_LEASE_SECONDS \(10.0\)") as error:
        Settings(lease_seconds=10, heartbeat_seconds=10)
    assert "secret" not in str(error.value)


def _hold_write_lock(path) -> sqlite3.Connection:
    """Another process's writer, as SQLite sees it: a connection of its own inside BEGIN IMMEDIATE."""
    other = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    other.execute("BEGIN IMMEDIATE")
    return other


def test_sqlite_write_waits_while_another_connection_writes_then_goes_on(tmp_path):
    path = tmp_path / "t3.sqlite"
    db = Database.from_url(f"sqlite:///{path}")
    with db.write() as session:
        session.execute(text("CREATE TABLE t (x)"))
    other = _hold_write_lock(path)
    wrote = threading.Event()

    def write() -> None:
        with db.write() as session:
            session.execute(text("INSERT INTO t VALUES (1)"))
        wrote.set()

    writer = threading.Thread(target=write)
    writer.start()
    assert not wrote.wait(0.3), "the write did not wait for the lock"
    other.execute("COMMIT")
    writer.join(10)
    assert wrote.is_set()
    with db.read() as session:
        assert session.execute(text("SELECT x FROM t")).scalars().all() == [1]
        assert session.execute(text("PRAGMA busy_timeout")).scalar() == SQLITE_BUSY_TIMEOUT_MS  # restored
    other.close()
    db.dispose()


def test_sqlite_write_gives_up_after_the_busy_timeout_saying_the_database_is_locked(tmp_path, monkeypatch):
    monkeypatch.setattr(storage_db, "SQLITE_BUSY_TIMEOUT_MS", 200)
    path = tmp_path / "t3.sqlite"
    db = Database.from_url(f"sqlite:///{path}")
    other = _hold_write_lock(path)
    try:
        with pytest.raises(OperationalError, match="database is locked"):
            with db.write() as session:
                session.execute(text("SELECT 1"))
    finally:
        other.close()
    with db.write() as session:  # the connection is usable again once the lock is free
        assert session.execute(text("SELECT 1")).scalar() == 1
    db.dispose()
