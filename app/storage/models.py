"""The database schema: SQLAlchemy 2 typed ORM models, portable between SQLite and PostgreSQL.

Conventions
- Ids are 32-character hex uuid4 strings, except the append-only logs (`attempts`, `llm_calls`,
  `plan_events`), which use autoincrement integers so their order is their id order.
- Timestamps are timezone-aware UTC (`UtcDateTime`; SQLite stores them naive, they come back in UTC).
- JSON columns hold `json.loads(model.model_dump_json())` of the app.domain records: infinite
  robustness is the string "Infinity" / "-Infinity" there. Float columns (`rho`) store +-inf as is:
  both SQLite REAL and PostgreSQL double precision accept infinity, so no NULL stands in for it.
- Migrations in migrations/ produce exactly this metadata (a test compares them).
"""

import uuid
from datetime import datetime, timezone
from typing import Any, cast

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Table,
    Text,
    TypeDecorator,
    UniqueConstraint,
    false,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from app.domain import PlanStatus, Stage

PLAN_STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
FINAL_STATUSES = ("succeeded", "failed", "cancelled")
EVENT_KINDS = ("status", "stage", "attempt", "finished")


def new_id() -> str:
    return uuid.uuid4().hex


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UtcDateTime(TypeDecorator[datetime]):
    """A timezone-aware UTC datetime on every backend; naive datetimes are refused."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError(f"naive datetime {value!r}: store timezone-aware UTC datetimes")
        return value.astimezone(timezone.utc)

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=timezone.utc)
        return value.astimezone(timezone.utc)


class Base(DeclarativeBase):
    # Named constraints, so Alembic's batch mode on SQLite can find and rebuild them.
    metadata = MetaData(
        naming_convention={
            "ix": "ix_%(table_name)s_%(column_0_N_name)s",
            "uq": "uq_%(table_name)s_%(column_0_N_name)s",
            "ck": "ck_%(table_name)s_%(constraint_name)s",
            "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
            "pk": "pk_%(table_name)s",
        }
    )
    type_annotation_map = {datetime: UtcDateTime, dict[str, Any]: JSON(none_as_null=True)}


def table_of(model: type[Base]) -> Table:
    """The model's table: for statements built once and run with parameters on the session's connection."""
    return cast(Table, model.__table__)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class ApiKey(Base):
    __tablename__ = "api_keys"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200))
    key_hash: Mapped[str] = mapped_column(String(64), unique=True, comment="sha256 hex of the key")
    prefix: Mapped[str] = mapped_column(String(8), comment="first 8 characters, for display")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    revoked_at: Mapped[datetime | None]


class Plan(Base):
    """A planning job: the request, its queue and lease state, its running totals and its outcome."""

    __tablename__ = "plans"
    __table_args__ = (
        UniqueConstraint("owner_key_id", "idempotency_key"),
        Index(None, "status", "created_at"),
        Index(None, "status", "lease_expires_at"),
        CheckConstraint(_in("status", PLAN_STATUSES), name="status"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    owner_key_id: Mapped[str | None] = mapped_column(String(32), ForeignKey("api_keys.id"))
    idempotency_key: Mapped[str | None] = mapped_column(String(255))
    request_hash: Mapped[str] = mapped_column(String(64), comment="sha256 of the canonical request JSON")

    status: Mapped[PlanStatus] = mapped_column(String(16), default="queued", server_default="queued")
    stage: Mapped[Stage | None] = mapped_column(String(16))
    scenario: Mapped[str] = mapped_column(String(100))
    instruction: Mapped[str | None] = mapped_column(Text)
    stl: Mapped[str | None] = mapped_column(Text)
    request: Mapped[dict[str, Any]] = mapped_column(JSON, comment="app.domain.PlanRequest")
    outcome: Mapped[dict[str, Any] | None] = mapped_column(comment="app.domain.PlanOutcome")
    rho: Mapped[float | None] = mapped_column(Float)
    reason: Mapped[str | None] = mapped_column(Text)

    attempts_count: Mapped[int] = mapped_column(default=0, server_default="0")
    llm_calls: Mapped[int] = mapped_column(default=0, server_default="0")
    prompt_tokens: Mapped[int] = mapped_column(default=0, server_default="0")
    completion_tokens: Mapped[int] = mapped_column(default=0, server_default="0")

    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_token: Mapped[int] = mapped_column(
        default=0, server_default="0", comment="fencing token: incremented at every claim"
    )
    lease_expires_at: Mapped[datetime | None]
    claims: Mapped[int] = mapped_column(default=0, server_default="0")
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]

    # The scenario version planned on (a user's map); null for a built-in, which `scenario_hash` still pins.
    scenario_version_id: Mapped[int | None] = mapped_column(ForeignKey("scenario_versions.id"))
    scenario_version: Mapped[int | None] = mapped_column(comment="the version number of a user's scenario")
    scenario_hash: Mapped[str | None] = mapped_column(String(64), comment="sha256 of the canonical scenario document")


class UserScenario(Base):
    """A map a user made through the API, owned by its API key (null: made while no key existed).

    Its name is unique per owner and never a built-in's; its versions are `ScenarioVersion` rows, never
    changed once written. Archiving hides it from listings and new plans; its plans keep their version.
    """

    __tablename__ = "scenarios"
    __table_args__ = (UniqueConstraint("owner_key_id", "name"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    owner_key_id: Mapped[str | None] = mapped_column(String(32), ForeignKey("api_keys.id"))
    name: Mapped[str] = mapped_column(String(64))
    latest_version: Mapped[int] = mapped_column(comment="the newest version's number")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    archived_at: Mapped[datetime | None]


class ScenarioVersion(Base):
    """One immutable version of a user's scenario: its canonical document and that document's sha256."""

    __tablename__ = "scenario_versions"
    __table_args__ = (UniqueConstraint("scenario_id", "version"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    scenario_id: Mapped[str] = mapped_column(String(32), ForeignKey("scenarios.id"))
    version: Mapped[int] = mapped_column(comment="1, 2, ... per scenario")
    document: Mapped[dict[str, Any]] = mapped_column(JSON, comment="app.scenarios.canonical_document")
    content_hash: Mapped[str] = mapped_column(String(64), comment="sha256 of the canonical document JSON")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class PlanAttempt(Base):
    """One stage try (app.domain.Attempt), numbered across every run of the plan."""

    __tablename__ = "attempts"
    __table_args__ = (UniqueConstraint("plan_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    plan_id: Mapped[str] = mapped_column(String(32), ForeignKey("plans.id", ondelete="CASCADE"))
    seq: Mapped[int] = mapped_column(comment="0-based position in the plan's whole history, across re-runs")
    run: Mapped[int] = mapped_column(comment="lease_token of the run that wrote it")
    stage: Mapped[str] = mapped_column(String(16))
    verdict: Mapped[str] = mapped_column(String(8))
    rho: Mapped[float | None] = mapped_column(Float)
    data: Mapped[dict[str, Any]] = mapped_column(JSON, comment="app.domain.Attempt")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class LlmCall(Base):
    """One HTTP request to an LLM endpoint, from Attempt.calls."""

    __tablename__ = "llm_calls"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    plan_id: Mapped[str] = mapped_column(String(32), ForeignKey("plans.id", ondelete="CASCADE"), index=True)
    attempt_id: Mapped[int] = mapped_column(ForeignKey("attempts.id", ondelete="CASCADE"), index=True)
    model: Mapped[str] = mapped_column(String(200))
    latency_s: Mapped[float] = mapped_column(Float)
    prompt_tokens: Mapped[int] = mapped_column(default=0)
    completion_tokens: Mapped[int] = mapped_column(default=0)
    status_code: Mapped[int | None]
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class PlanEvent(Base):
    """A progress event; its id is the SSE event id. Written in the transaction of the change it announces."""

    __tablename__ = "plan_events"
    __table_args__ = (Index(None, "plan_id", "id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    plan_id: Mapped[str] = mapped_column(String(32), ForeignKey("plans.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(16), comment="status | stage | progress | attempt | finished")
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class CachedController(Base):
    """A controller that passed motional verification, reused for robots of the same model.

    Mirrors app.controller.cache.CachedController; `robot_key` is its `key` (kinematics, limits,
    simulator version and case library hashed together).
    """

    __tablename__ = "controllers"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    robot_key: Mapped[str] = mapped_column(String(200), unique=True)
    code: Mapped[str] = mapped_column(Text)
    source: Mapped[str] = mapped_column(String(16), comment="llm | reference | user")
    model: Mapped[str | None] = mapped_column(String(200), comment="the LLM that wrote it")
    robot: Mapped[dict[str, Any]] = mapped_column(JSON, comment="app.controller RobotKinematics")
    cases_passed: Mapped[int] = mapped_column(default=0)
    min_rho: Mapped[float | None] = mapped_column(Float, comment="lowest robustness over the cases")
    created_at: Mapped[datetime] = mapped_column(default=utcnow, comment="when it was verified")
