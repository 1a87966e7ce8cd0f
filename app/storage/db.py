"""Engine and sessions. One `Database` per process; a unit of work is one `with db.write() as session:`.

SQLite (the embedded default) gets WAL, a busy timeout and foreign keys on every connection, and
SQLAlchemy takes over BEGIN from pysqlite (the documented recipe) so that every write transaction is
`BEGIN IMMEDIATE` (retried at a short fixed interval while another process writes): it takes the write
lock up front instead of failing with "database is locked" when a deferred read snapshot tries to upgrade.
Read-only units (`db.read()`) use a plain deferred BEGIN, so readers never wait for writers under WAL.
PostgreSQL needs none of this.

Never keep a session open across an LLM call or a simulation: it would hold the write lock.
"""

import json
import logging
import math
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

from sqlalchemy import CursorResult, Engine, Executable, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings

log = logging.getLogger(__name__)

SQLITE_BUSY_TIMEOUT_MS = 30_000
SQLITE_LOCK_POLL_S = 0.001
SQLITE_FIXED_WAL_RESET = (3, 51, 3)
MAX_POOL_OVERFLOW = 64
_BEGIN_OPTION = "t3_sqlite_begin"


def jsonable(value: Any) -> Any:
    """`value` with every non-finite float replaced by "Infinity" / "-Infinity" / "NaN" (JSON has none)."""
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("Infinity" if value > 0 else "-Infinity")
    if isinstance(value, dict):
        return {key: jsonable(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(item) for item in value]
    return value


def rows_changed(session: Session, statement: Executable) -> int:
    """Run the UPDATE or DELETE `statement`; how many rows it changed."""
    return cast(CursorResult[Any], session.execute(statement)).rowcount


def clean_text(value: str | None) -> str | None:
    """`value` safe for a text column: PostgreSQL refuses NUL characters (LLM replies and errors may hold them)."""
    return value.replace("\x00", "\ufffd") if value else value


class EncodedJson(str):
    """A JSON column's value as JSON text already (a pydantic `model_dump_json`, non-finite floats as strings):
    stored as it is. Decoding it only for the serializer to encode it again cost more than the write of a
    plan's trajectory."""


def _json_serializer(value: Any) -> str:
    if isinstance(value, EncodedJson):
        return value
    # allow_nan=False: a bare Infinity is not JSON (PostgreSQL refuses it); convert with `jsonable` first.
    return json.dumps(value, allow_nan=False, separators=(",", ":"))


def create_database_engine(url: str, *, foreign_keys: bool = True, echo: bool = False) -> Engine:
    """An engine for `url` with T3's connection settings (see the module docstring).

    `foreign_keys=False` is for migrations only: a batch table rebuild with foreign keys on deletes the
    child rows of a cascading foreign key.
    """
    parsed = make_url(url)
    # The pool never limits concurrency: a worker's database threads and the API's thread pool bound it.
    pool = dict(pool_size=5, max_overflow=MAX_POOL_OVERFLOW)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, echo=echo, pool_pre_ping=True, json_serializer=_json_serializer, **pool)

    if parsed.database and parsed.database != ":memory:" and not parsed.database.startswith("file:"):
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
    in_memory = parsed.database in (None, "", ":memory:")
    engine = create_engine(url, echo=echo, json_serializer=_json_serializer, **({} if in_memory else pool))

    @event.listens_for(engine, "connect")
    def _configure(dbapi_connection: sqlite3.Connection, _record: Any) -> None:
        dbapi_connection.isolation_level = None  # pysqlite must not emit BEGIN; SQLAlchemy does, below
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")
        cursor.execute("PRAGMA journal_mode = WAL")
        cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.execute(f"PRAGMA foreign_keys = {'ON' if foreign_keys else 'OFF'}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(connection: Any) -> None:
        mode = connection.get_execution_options().get(_BEGIN_OPTION, "IMMEDIATE")
        dbapi_connection = connection.connection.dbapi_connection
        if mode == "IMMEDIATE":
            _begin_immediate(dbapi_connection)
        else:
            # On the DB-API connection, as BEGIN IMMEDIATE is: a read's whole BEGIN then costs ~0.02 ms,
            # not the ~0.15 ms of a statement through SQLAlchemy's execution path.
            dbapi_connection.execute(f"BEGIN {mode}")

    return engine


def _begin_immediate(dbapi_connection: sqlite3.Connection) -> None:
    """BEGIN IMMEDIATE, retried every `SQLITE_LOCK_POLL_S` while another process holds the write lock.

    SQLite's own busy handler backs off (1, 2, 5, 10, ... up to 100 ms between tries), so a short
    transaction of the API could wait 100 ms behind a worker whose writes come one after another;
    polling at a fixed short interval takes the lock soon after it is free. Gives up, like the busy
    timeout, after `SQLITE_BUSY_TIMEOUT_MS`.
    """
    deadline = time.monotonic() + SQLITE_BUSY_TIMEOUT_MS / 1000
    dbapi_connection.execute("PRAGMA busy_timeout = 0")
    try:
        while True:
            try:
                dbapi_connection.execute("BEGIN IMMEDIATE")
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
            time.sleep(SQLITE_LOCK_POLL_S)
    finally:
        dbapi_connection.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")


class Database:
    """The engine plus the two kinds of unit of work. Build one per process with `Database.from_settings`."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.is_sqlite = engine.dialect.name == "sqlite"
        self._writer = sessionmaker(engine, expire_on_commit=False)
        self._reader = sessionmaker(engine.execution_options(**{_BEGIN_OPTION: "DEFERRED"}), expire_on_commit=False)

    @classmethod
    def from_url(cls, url: str, *, echo: bool = False) -> "Database":
        return cls(create_database_engine(url, echo=echo))

    @classmethod
    def from_settings(cls, settings: Settings) -> "Database":
        return cls.from_url(settings.sqlalchemy_url)

    @contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction (BEGIN IMMEDIATE on SQLite): commits on exit, rolls back on error."""
        with self._writer.begin() as session:
            yield session

    @contextmanager
    def read(self) -> Iterator[Session]:
        """A read-only unit (deferred BEGIN on SQLite); closed (so rolled back) on exit, objects stay loaded."""
        with self._reader() as session:
            yield session

    def dispose(self) -> None:
        self.engine.dispose()

    def log_library(self, *, other_writers: bool) -> None:
        """Log, once at a process's start, the database and (SQLite) the library version it runs on.

        `other_writers`: other processes write this database too (a worker beside the API), which is
        what an old SQLite's WAL-reset bug needs; a warning then says how to avoid it.
        """
        if not self.is_sqlite:
            log.info("database %s", self.engine.url.render_as_string(hide_password=True))
            return
        log.info("SQLite library %s, database %s", sqlite3.sqlite_version, self.engine.url.database)
        if other_writers and sqlite3.sqlite_version_info < SQLITE_FIXED_WAL_RESET:
            log.warning(
                "SQLite %s has the WAL-reset corruption bug fixed in 3.51.3, which needs several processes "
                "writing one database, as the API and its worker processes do: use PostgreSQL "
                "(DATABASE_URL=postgresql+psycopg://...) or a Python built with SQLite 3.51.3 or newer",
                sqlite3.sqlite_version,
            )


def redacted_url(url: str) -> str:
    """`url` with its password hidden, for logs and messages."""
    return make_url(url).render_as_string(hide_password=True)
