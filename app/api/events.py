"""The server-sent event stream of one plan, read from `plan_events`, woken by one shared poller.

Polling works across processes on SQLite and PostgreSQL alike: a worker anywhere writes an event in
the transaction of the change it announces. One `PlanEventHub` per API process polls, in one query,
the newest event id of every plan that has an open stream, and wakes that plan's streams when it
moves; an idle stream costs no query of its own. Each event goes out as `id: <event id>`,
`event: <kind>` (`status`, `stage`, `attempt`, `progress`, `finished`), `data: <JSON>`; the stream ends
after `finished`, and a comment line keeps idle connections (and proxies) alive. The hub also caps the
streams (and waiting long-polls) one API key holds open, ends a key's streams within one poll of its
revocation, and ends every stream at once when the server shuts down (`end_streams`). Long-polls of
`GET /plans/{id}` wait on the same watches.
"""

import asyncio
import json
import logging
import time
from collections.abc import AsyncIterator, Collection
from dataclasses import dataclass, field

import anyio
from sqlalchemy.orm import Session

from app.api.problems import Problem
from app.storage import plans as store
from app.storage.db import Database, jsonable

log = logging.getLogger(__name__)

RETRY_MS = 2000
_BATCH = 100


def format_event(event_id: int, kind: str, data: dict) -> str:
    payload = json.dumps(jsonable(data), separators=(",", ":"), allow_nan=False)
    return f"id: {event_id}\nevent: {kind}\ndata: {payload}\n\n"


def _poll(
    database: Database, plan_id: str, after_id: int, key: str
) -> tuple[str | None, list[tuple[int, str, dict]], bool]:
    """The plan's status, its events after `after_id`, and whether `key` may still read them."""
    # Status first, events second: events are written in the transaction that sets a final status, so
    # a final status read here guarantees its `finished` event is visible to the next read (this holds
    # under PostgreSQL's per-statement snapshots too). The key last: a revoke committed before any
    # event read here is seen, so no event written after a revoke goes out.
    with database.read() as session:
        status = store.plan_status(session, plan_id)
        rows = store.events_after(session, plan_id, after_id, limit=_BATCH)
        batch = [(row.id, row.kind, {**row.data, "at": row.created_at.isoformat()}) for row in rows]
        allowed = not _inactive_keys(session, [key])
    return status, batch, allowed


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
    """One open stream (or waiting long-poll) of `plan_id`, counted against a key; `release` is idempotent.
    `ended` turns true when the stream must stop: the key was revoked, or the server is shutting down."""

    def __init__(self, hub: "PlanEventHub", key: str, plan_id: str) -> None:
        self._hub, self.key, self.plan_id = hub, key, plan_id
        self._held = True
        self.ended = False

    def release(self) -> None:
        if self._held:
            self._held = False
            self._hub._release(self)


class PlanEventHub:
    """One poller for every plan followed in this API process, the per-key stream cap, and the checks
    that end streams: each poll also asks whether the keys holding streams are still active (a revoked
    key's streams end within one poll), and `end_streams` ends them all at shutdown."""

    def __init__(self, database: Database, *, poll_seconds: float, max_streams_per_key: int) -> None:
        self.database = database
        self.poll_seconds = poll_seconds
        self.max_streams_per_key = max_streams_per_key
        self.closing = False
        self._watches: dict[str, _Watch] = {}
        self._slots: dict[str, set[StreamSlot]] = {}
        self._poller: asyncio.Task | None = None

    def open_stream(self, key_id: str | None, plan_id: str) -> StreamSlot:
        """Count a new stream against `key_id`, or raise a 429 `Problem` when it holds the most allowed."""
        slot = self.try_hold(key_id, plan_id)
        if slot is None:
            raise Problem(
                429,
                "too-many-event-streams",
                f"This API key holds {self.max_streams_per_key} event streams open, the limit "
                "(T3_MAX_EVENT_STREAMS_PER_KEY); close one, or poll GET /plans/{id} instead.",
                title="Too many event streams",
                headers={"Retry-After": "5"},
                limit=self.max_streams_per_key,
            )
        return slot

    def try_hold(self, key_id: str | None, plan_id: str) -> StreamSlot | None:
        """A slot counted against `key_id`, or None when it holds the most allowed."""
        key = key_id or ANONYMOUS
        held = self._slots.setdefault(key, set())
        if len(held) >= self.max_streams_per_key:
            if not held:
                del self._slots[key]
            return None
        slot = StreamSlot(self, key, plan_id)
        slot.ended = self.closing
        held.add(slot)
        return slot

    def streams_held(self, key_id: str | None) -> int:
        return len(self._slots.get(key_id or ANONYMOUS, ()))

    def _release(self, slot: StreamSlot) -> None:
        held = self._slots.get(slot.key)
        if held is not None:
            held.discard(slot)
            if not held:
                del self._slots[slot.key]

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

    def end_streams(self) -> None:
        """Shutting down: every open stream ends and every waiting long-poll answers now, so the server
        does not wait out its graceful-shutdown timeout and then cancel them."""
        self.closing = True
        for held in self._slots.values():
            for slot in held:
                slot.ended = True
        for watch in self._watches.values():
            watch.bump()

    async def close(self) -> None:
        self.end_streams()
        if self._poller is not None:
            self._poller.cancel()
            await asyncio.gather(self._poller, return_exceptions=True)

    async def _poll_forever(self) -> None:
        while self._watches:
            plan_ids, keys = list(self._watches), list(self._slots)
            try:
                newest, inactive = await anyio.to_thread.run_sync(_poll_round, self.database, plan_ids, keys)
            except Exception:
                log.exception("polling %d followed plans for new events failed; retrying", len(plan_ids))
                newest, inactive = {}, set()
            for key in inactive:
                for slot in self._slots.get(key, ()):
                    slot.ended = True
                    if (watch := self._watches.get(slot.plan_id)) is not None:
                        watch.bump()
            for plan_id, event_id in newest.items():
                watch = self._watches.get(plan_id)
                if watch is not None and event_id != watch.newest_event_id:
                    # The first sighting wakes the streams too: an event may have landed between a
                    # stream's own read and this poll.
                    watch.newest_event_id = event_id
                    watch.bump()
            await asyncio.sleep(self.poll_seconds)


ANONYMOUS = "anonymous"


def _poll_round(database: Database, plan_ids: list[str], keys: list[str]) -> tuple[dict[str, int], set[str]]:
    """The newest event id of each followed plan, and which of the keys holding streams are no longer
    active, in one session."""
    with database.read() as session:
        return store.newest_event_ids(session, plan_ids), _inactive_keys(session, keys)


def _inactive_keys(session: Session, keys: list[str]) -> set[str]:
    """Which of `keys` may no longer read: revoked API keys, and anonymous callers once any active key
    exists (as `get_caller` decides)."""
    key_ids = [key for key in keys if key != ANONYMOUS]
    inactive = store.inactive_api_key_ids(session, key_ids) if key_ids else set()
    if ANONYMOUS in keys and store.any_active_api_key(session):
        inactive.add(ANONYMOUS)
    return inactive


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
    """Events of `plan_id` after `after_id`, until its `finished` event (or until it is gone, its key is
    revoked or the server shuts down)."""
    watch = hub.follow(plan_id)
    try:
        yield f"retry: {RETRY_MS}\n\n"
        last_write = time.monotonic()
        while True:
            if slot.ended:
                # Shutting down (the client reconnects after `retry`), or the key was revoked (a
                # reconnect gets the 401 that GET answers).
                why = "the server is shutting down" if hub.closing else "the API key is no longer valid"
                yield f": stream ended: {why}\n\n"
                return
            # Read the generation before the events: a change after the read bumps it past this.
            generation = watch.generation
            status, batch, allowed = await anyio.to_thread.run_sync(_poll, database, plan_id, after_id, slot.key)
            if not allowed:
                slot.ended = True
                continue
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
