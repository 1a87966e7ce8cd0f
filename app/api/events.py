"""The server-sent event stream of one plan, read from `plan_events`, woken by one shared poller.

Polling works across processes on SQLite and PostgreSQL alike: a worker anywhere writes an event in
the transaction of the change it announces. One `PlanEventHub` per API process polls, in one query,
the newest event id of every plan that has an open stream, and wakes that plan's streams when it
moves; an idle stream costs no query of its own. Each event goes out as `id: <event id>`,
`event: <kind>` (`status`, `stage`, `attempt`, `progress`, `finished`), `data: <JSON>`; the stream ends
after `finished`, and a comment line keeps idle connections (and proxies) alive. The hub also caps the
streams one API key holds open.
"""

import asyncio
import json
import logging
import time
from collections.abc import AsyncIterator, Collection
from dataclasses import dataclass, field

import anyio

from app.api.problems import Problem
from app.storage import plans as store
from app.storage.db import Database, jsonable

log = logging.getLogger(__name__)

RETRY_MS = 2000
_BATCH = 100


def format_event(event_id: int, kind: str, data: dict) -> str:
    payload = json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False)
    return f"id: {event_id}\nevent: {kind}\ndata: {payload}\n\n"


def _poll(database: Database, plan_id: str, after_id: int) -> tuple[str | None, list[tuple[int, str, dict]]]:
    # Status first, events second: events are written in the transaction that sets a final status, so
    # a final status read here guarantees its `finished` event is visible to the next read (this holds
    # under PostgreSQL's per-statement snapshots too).
    with database.read() as session:
        status = store.plan_status(session, plan_id)
        rows = store.events_after(session, plan_id, after_id, limit=_BATCH)
        batch = [(row.id, row.kind, {**row.data, "at": row.created_at.isoformat()}) for row in rows]
    return status, batch


@dataclass
class _Watch:
    """The followers of one plan: `generation` grows each time the poller saw a new event."""

    followers: int = 0
    newest_event_id: int | None = None
    generation: int = 0
    changed: asyncio.Event = field(default_factory=asyncio.Event)

    def bump(self) -> None:
        self.generation += 1
        changed, self.changed = self.changed, asyncio.Event()
        changed.set()

    async def wait_past(self, generation: int, timeout: float) -> bool:
        """Wait until the generation is past `generation`; False when `timeout` passed first."""
        while self.generation <= generation:
            try:
                await asyncio.wait_for(self.changed.wait(), timeout)
            except TimeoutError:
                return False
        return True


class StreamSlot:
    """One open stream counted against a key; `release` is idempotent."""

    def __init__(self, counts: dict[str, int], key: str) -> None:
        self._counts, self._key, self._held = counts, key, True

    def release(self) -> None:
        if self._held:
            self._held = False
            self._counts[self._key] -= 1
            if not self._counts[self._key]:
                del self._counts[self._key]


class PlanEventHub:
    """One poller for every plan followed in this API process, and the per-key stream cap."""

    def __init__(self, database: Database, *, poll_seconds: float, max_streams_per_key: int) -> None:
        self.database = database
        self.poll_seconds = poll_seconds
        self.max_streams_per_key = max_streams_per_key
        self._watches: dict[str, _Watch] = {}
        self._streams_per_key: dict[str, int] = {}
        self._poller: asyncio.Task | None = None

    def open_stream(self, key_id: str | None) -> StreamSlot:
        """Count a new stream against `key_id`, or raise a 429 `Problem` when it holds the most allowed."""
        key = key_id or "anonymous"
        held = self._streams_per_key.get(key, 0)
        if held >= self.max_streams_per_key:
            raise Problem(
                429,
                "too-many-event-streams",
                f"This API key holds {held} event streams open, the limit (T3_MAX_EVENT_STREAMS_PER_KEY); "
                "close one, or poll GET /plans/{id} instead.",
                title="Too many event streams",
                headers={"Retry-After": "5"},
                limit=self.max_streams_per_key,
            )
        self._streams_per_key[key] = held + 1
        return StreamSlot(self._streams_per_key, key)

    def follow(self, plan_id: str) -> _Watch:
        watch = self._watches.setdefault(plan_id, _Watch())
        watch.followers += 1
        if self._poller is None or self._poller.done():
            self._poller = asyncio.create_task(self._poll_forever())
        return watch

    def unfollow(self, plan_id: str) -> None:
        watch = self._watches.get(plan_id)
        if watch is not None:
            watch.followers -= 1
            if watch.followers <= 0:
                del self._watches[plan_id]

    async def close(self) -> None:
        if self._poller is not None:
            self._poller.cancel()
            await asyncio.gather(self._poller, return_exceptions=True)

    async def _poll_forever(self) -> None:
        while self._watches:
            plan_ids = list(self._watches)
            try:
                newest = await anyio.to_thread.run_sync(_newest_event_ids, self.database, plan_ids)
            except Exception:
                log.exception("polling %d followed plans for new events failed; retrying", len(plan_ids))
                newest = {}
            for plan_id, event_id in newest.items():
                watch = self._watches.get(plan_id)
                if watch is not None and event_id != watch.newest_event_id:
                    # The first sighting wakes the streams too: an event may have landed between a
                    # stream's own read and this poll.
                    watch.newest_event_id = event_id
                    watch.bump()
            await asyncio.sleep(self.poll_seconds)


def _newest_event_ids(database: Database, plan_ids: list[str]) -> dict[str, int]:
    with database.read() as session:
        return store.newest_event_ids(session, plan_ids)


async def plan_event_stream(
    database: Database,
    hub: PlanEventHub,
    plan_id: str,
    *,
    after_id: int,
    heartbeat_seconds: float,
    final_statuses: Collection[str],
    slot: StreamSlot,
) -> AsyncIterator[str]:
    """Events of `plan_id` after `after_id`, until its `finished` event (or until it is gone)."""
    watch = hub.follow(plan_id)
    try:
        yield f"retry: {RETRY_MS}\n\n"
        last_write = time.monotonic()
        while True:
            # Read the generation before the events: a change after the read bumps it past this.
            generation = watch.generation
            status, batch = await anyio.to_thread.run_sync(_poll, database, plan_id, after_id)
            for event_id, kind, data in batch:
                yield format_event(event_id, kind, data)
                after_id = event_id
                last_write = time.monotonic()
                if kind == "finished":
                    return
            if len(batch) == _BATCH:
                continue
            if status is None or (status in final_statuses and not batch):
                # Gone, or finished with its `finished` event already sent before this connection resumed.
                return
            idle_left = heartbeat_seconds - (time.monotonic() - last_write)
            if not await watch.wait_past(generation, max(0.0, idle_left)):
                yield ": heartbeat\n\n"
                last_write = time.monotonic()
    finally:
        hub.unfollow(plan_id)
        slot.release()
