"""Telling idle workers that a plan was queued, across processes, so that none waits out its idle poll.

On PostgreSQL the transaction that queues a plan sends `NOTIFY t3_plan_queued` (delivered when it
commits), and each worker listens on a connection of its own (`QueuedPlanListener`). SQLite has no such
thing: `t3 serve` tells the workers it started on their standard input, and any other worker polls.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from sqlalchemy import text
from sqlalchemy.orm import Session

from app.storage.db import Database

log = logging.getLogger(__name__)

CHANNEL = "t3_plan_queued"
_RECONNECT_S = 5.0
_CHECK_STOP_S = 1.0


def announce_queued(session: Session) -> None:
    """Have the listening workers claim when `session`'s transaction commits (PostgreSQL; else nothing)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text(f"NOTIFY {CHANNEL}"))


class QueuedPlanListener:
    """A thread calling `on_queued()` at each plan queued on PostgreSQL (and once at each (re)connection:
    one may have been queued while it was not listening), until `close()`."""

    def __init__(self, database: Database, on_queued: Callable[[], None]) -> None:
        self._conninfo = database.engine.url.set(drivername="postgresql").render_as_string(hide_password=False)
        self._on_queued = on_queued
        self._closed = threading.Event()
        self._thread = threading.Thread(target=self._listen, name="t3-queued-plans", daemon=True)
        self._thread.start()

    @classmethod
    def start(cls, database: Database, on_queued: Callable[[], None]) -> QueuedPlanListener | None:
        """A listener where the database can send notifications (PostgreSQL), else None."""
        return cls(database, on_queued) if database.engine.dialect.name == "postgresql" else None

    def close(self) -> None:
        """Stop listening: the thread sees it within a second and closes its connection (not waited for)."""
        self._closed.set()

    def _listen(self) -> None:
        import psycopg  # the PostgreSQL driver: only a process on PostgreSQL gets here

        while not self._closed.is_set():
            try:
                with psycopg.connect(self._conninfo, autocommit=True) as connection:
                    connection.execute(f"LISTEN {CHANNEL}")
                    self._on_queued()
                    while not self._closed.is_set():
                        for _ in connection.notifies(timeout=_CHECK_STOP_S):
                            self._on_queued()
            except psycopg.Error as exc:
                log.warning("listening for queued plans failed (%s); polling only, again in %.0f s", exc, _RECONNECT_S)
                self._closed.wait(_RECONNECT_S)
