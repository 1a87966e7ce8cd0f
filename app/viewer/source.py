"""Where the replay page reads plans from: the `PlanSource` protocol and its database implementation.

The viewer only reads. `DatabasePlanSource` opens one short read-only unit of work per call
(`Database.read()`), so it never holds a lock, and other processes' writes (the API, workers) become
visible at the next call: the page polls `changes(cursor)` about once a second for live updates.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Protocol

from sqlalchemy import func, select

from app.domain import Check, Pose
from app.scenarios import Scenario
from app.storage import ApiKey, Database, Plan, PlanAttempt, PlanEvent
from app.storage.scenarios import plan_scenario


@dataclass(frozen=True)
class PlanSummary:
    """One row of the plan picker."""

    id: str
    status: str
    scenario: str
    instruction: str | None
    created_at: datetime
    attempts_count: int = 0


@dataclass(frozen=True)
class PlanRecord:
    """What the side panel and the scene need of a plan."""

    id: str
    status: str
    scenario: str
    instruction: str | None
    stl: str | None
    created_at: datetime
    stage: str | None = None
    request: Mapping[str, Any] = field(default_factory=dict)
    outcome: Mapping[str, Any] | None = None
    rho: float | None = None
    reason: str | None = None
    attempts_count: int = 0
    llm_calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    started_at: datetime | None = None
    finished_at: datetime | None = None
    owner_key_id: str | None = None  # the API key the plan belongs to (None: made without one)

    @property
    def start(self) -> Pose | None:
        """The start pose the request asked for (None: the scenario's robot start)."""
        start = (self.request or {}).get("start")
        return Pose.model_validate(start) if start else None

    @property
    def spec_stl(self) -> str | None:
        """The instruction's STL: given, or translated (kept in the outcome)."""
        return self.stl or (self.outcome or {}).get("stl")


@dataclass(frozen=True)
class AttemptRecord:
    """One stored attempt; `data` is the `app.domain.Attempt` JSON dump."""

    seq: int
    stage: str
    verdict: str
    rho: float | None
    data: Mapping[str, Any]
    created_at: datetime | None = None

    @property
    def parsed(self) -> Any:
        return self.data.get("parsed")

    @property
    def explanation(self) -> str | None:
        return self.data.get("explanation") or self.data.get("parse_error")

    @property
    def check(self) -> Check | None:
        """The STL check that judged the attempt (None for attempts stored before attempts named it)."""
        return self.data.get("check")


@dataclass(frozen=True)
class Changes:
    """What changed since a cursor: plans with new events that change the page (attempts, status, stage; not
    `progress`) and whether new plans exist."""

    cursor: Any
    plan_ids: frozenset[str] = frozenset()
    new_plans: bool = False

    def __bool__(self) -> bool:
        return bool(self.plan_ids) or self.new_plans


class PlanSource(Protocol):
    """Read access to plans for the viewer. Calls come from viser's and the viewer's threads."""

    def recent_plans(self, limit: int = 50, *, of_key: str | None = None) -> list[PlanSummary]:
        """The newest plans first; with `of_key`, only the plans of that API key (None: every plan)."""
        ...

    def plan(self, plan_id: str) -> PlanRecord | None: ...

    def attempts(self, plan_id: str) -> list[AttemptRecord]:
        """Every attempt of the plan, in `seq` order."""
        ...

    def changes(self, cursor: Any | None) -> Changes:
        """Changes after `cursor` (None: nothing, only a cursor for "now"); pass the returned cursor next."""
        ...

    def active_api_keys(self) -> frozenset[str]:
        """The ids of the API keys not revoked (while there is one, the page needs a plan link's token)."""
        ...

    def scenario_of(self, plan_id: str, folder: Path | str | None) -> Scenario | None:
        """The scenario the plan was planned on: the version it recorded of a user's map, or the built-in of
        its name from `folder` (None: no such plan). Raises `ScenarioError` for a built-in that is gone."""
        ...


@dataclass(frozen=True)
class _Cursor:
    event_id: int
    plan_count: int
    newest_plan: datetime | None


class DatabasePlanSource:
    """`PlanSource` on `app.storage`: short read-only transactions, safe across processes."""

    def __init__(self, db: Database) -> None:
        self.db = db

    def recent_plans(self, limit: int = 50, *, of_key: str | None = None) -> list[PlanSummary]:
        query = (
            select(Plan.id, Plan.status, Plan.scenario, Plan.instruction, Plan.created_at, Plan.attempts_count)
            .order_by(Plan.created_at.desc(), Plan.id.desc())
            .limit(limit)
        )
        if of_key is not None:
            query = query.where(Plan.owner_key_id == of_key)
        with self.db.read() as session:
            return [PlanSummary(*row) for row in session.execute(query).all()]

    def plan(self, plan_id: str) -> PlanRecord | None:
        with self.db.read() as session:
            row = session.get(Plan, plan_id)
            if row is None:
                return None
            return PlanRecord(
                id=row.id, status=row.status, scenario=row.scenario, instruction=row.instruction, stl=row.stl,
                created_at=row.created_at, stage=row.stage, request=row.request or {}, outcome=row.outcome,
                rho=row.rho, reason=row.reason, attempts_count=row.attempts_count, llm_calls=row.llm_calls,
                prompt_tokens=row.prompt_tokens, completion_tokens=row.completion_tokens,
                started_at=row.started_at, finished_at=row.finished_at, owner_key_id=row.owner_key_id,
            )

    def scenario_of(self, plan_id: str, folder: Path | str | None) -> Scenario | None:
        with self.db.read() as session:
            resolved = plan_scenario(session, plan_id, folder=folder)
        return None if resolved is None else resolved.scenario

    def attempts(self, plan_id: str) -> list[AttemptRecord]:
        query = (
            select(PlanAttempt.seq, PlanAttempt.stage, PlanAttempt.verdict, PlanAttempt.rho, PlanAttempt.data,
                   PlanAttempt.created_at)
            .where(PlanAttempt.plan_id == plan_id)
            .order_by(PlanAttempt.seq)
        )
        with self.db.read() as session:
            return [AttemptRecord(*row) for row in session.execute(query).all()]

    def changes(self, cursor: Any | None) -> Changes:
        with self.db.read() as session:
            event_id = session.execute(select(func.coalesce(func.max(PlanEvent.id), 0))).scalar_one()
            plan_count, newest = session.execute(select(func.count(Plan.id), func.max(Plan.created_at))).one()
            now = _Cursor(event_id, plan_count, _aware(newest))
            if cursor is None:
                return Changes(now)
            changed: set[str] = set()
            if event_id > cursor.event_id:
                changed.update(
                    session.execute(
                        select(PlanEvent.plan_id)
                        .where(PlanEvent.id > cursor.event_id, PlanEvent.kind != "progress")  # nothing drawn changes
                        .distinct()
                    ).scalars()
                )
        new_plans = (now.plan_count, now.newest_plan) != (cursor.plan_count, cursor.newest_plan)
        return Changes(now, frozenset(changed), new_plans)

    def active_api_keys(self) -> frozenset[str]:
        with self.db.read() as session:
            return frozenset(session.scalars(select(ApiKey.id).where(ApiKey.revoked_at.is_(None))))


def _aware(value: datetime | None) -> datetime | None:
    # func.max bypasses the column type on SQLite, so the timestamp may come back as naive or as text.
    if value is None or isinstance(value, datetime):
        return value
    return datetime.fromisoformat(str(value))
