"""Initial schema: api keys, plans, attempts, LLM calls, plan events, cached controllers.

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from app.storage.models import UtcDateTime

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "api_keys",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("key_hash", sa.String(64), nullable=False, comment="sha256 hex of the key"),
        sa.Column("prefix", sa.String(8), nullable=False, comment="first 8 characters, for display"),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.Column("revoked_at", UtcDateTime(), nullable=True),
        sa.PrimaryKeyConstraint("id", name="pk_api_keys"),
        sa.UniqueConstraint("key_hash", name="uq_api_keys_key_hash"),
    )
    op.create_table(
        "plans",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.Column("updated_at", UtcDateTime(), nullable=False),
        sa.Column("owner_key_id", sa.String(32), nullable=True),
        sa.Column("idempotency_key", sa.String(255), nullable=True),
        sa.Column("request_hash", sa.String(64), nullable=False, comment="sha256 of the canonical request JSON"),
        sa.Column("status", sa.String(16), server_default="queued", nullable=False),
        sa.Column("stage", sa.String(16), nullable=True),
        sa.Column("scenario", sa.String(100), nullable=False),
        sa.Column("instruction", sa.Text(), nullable=True),
        sa.Column("stl", sa.Text(), nullable=True),
        sa.Column("request", sa.JSON(), nullable=False, comment="app.domain.PlanRequest"),
        sa.Column("outcome", sa.JSON(none_as_null=True), nullable=True, comment="app.domain.PlanOutcome"),
        sa.Column("rho", sa.Float(), nullable=True),
        sa.Column("reason", sa.Text(), nullable=True),
        sa.Column("attempts_count", sa.Integer(), server_default="0", nullable=False),
        sa.Column("llm_calls", sa.Integer(), server_default="0", nullable=False),
        sa.Column("prompt_tokens", sa.Integer(), server_default="0", nullable=False),
        sa.Column("completion_tokens", sa.Integer(), server_default="0", nullable=False),
        sa.Column("cancel_requested", sa.Boolean(), server_default=sa.false(), nullable=False),
        sa.Column("lease_owner", sa.String(200), nullable=True),
        sa.Column(
            "lease_token", sa.Integer(), server_default="0", nullable=False,
            comment="fencing token: incremented at every claim",
        ),
        sa.Column("lease_expires_at", UtcDateTime(), nullable=True),
        sa.Column("claims", sa.Integer(), server_default="0", nullable=False),
        sa.Column("started_at", UtcDateTime(), nullable=True),
        sa.Column("finished_at", UtcDateTime(), nullable=True),
        sa.ForeignKeyConstraint(["owner_key_id"], ["api_keys.id"], name="fk_plans_owner_key_id_api_keys"),
        sa.PrimaryKeyConstraint("id", name="pk_plans"),
        sa.UniqueConstraint("owner_key_id", "idempotency_key", name="uq_plans_owner_key_id_idempotency_key"),
    )
    op.create_index("ix_plans_status_created_at", "plans", ["status", "created_at"])
    op.create_table(
        "attempts",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("plan_id", sa.String(32), nullable=False),
        sa.Column(
            "seq", sa.Integer(), nullable=False,
            comment="0-based position in the plan's whole history, across re-runs",
        ),
        sa.Column("run", sa.Integer(), nullable=False, comment="lease_token of the run that wrote it"),
        sa.Column("stage", sa.String(16), nullable=False),
        sa.Column("verdict", sa.String(8), nullable=False),
        sa.Column("rho", sa.Float(), nullable=True),
        sa.Column("data", sa.JSON(), nullable=False, comment="app.domain.Attempt"),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name="fk_attempts_plan_id_plans", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_attempts"),
        sa.UniqueConstraint("plan_id", "seq", name="uq_attempts_plan_id_seq"),
    )
    op.create_table(
        "llm_calls",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("plan_id", sa.String(32), nullable=False),
        sa.Column("attempt_id", sa.Integer(), nullable=False),
        sa.Column("model", sa.String(200), nullable=False),
        sa.Column("latency_s", sa.Float(), nullable=False),
        sa.Column("prompt_tokens", sa.Integer(), nullable=False),
        sa.Column("completion_tokens", sa.Integer(), nullable=False),
        sa.Column("status_code", sa.Integer(), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["attempt_id"], ["attempts.id"], name="fk_llm_calls_attempt_id_attempts", ondelete="CASCADE"
        ),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name="fk_llm_calls_plan_id_plans", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_llm_calls"),
    )
    op.create_index("ix_llm_calls_plan_id", "llm_calls", ["plan_id"])
    op.create_index("ix_llm_calls_attempt_id", "llm_calls", ["attempt_id"])
    op.create_table(
        "plan_events",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("plan_id", sa.String(32), nullable=False),
        sa.Column("kind", sa.String(16), nullable=False, comment="status | stage | attempt | finished"),
        sa.Column("data", sa.JSON(), nullable=False),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name="fk_plan_events_plan_id_plans", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_plan_events"),
    )
    op.create_index("ix_plan_events_plan_id_id", "plan_events", ["plan_id", "id"])
    op.create_table(
        "controllers",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("robot_key", sa.String(200), nullable=False),
        sa.Column("code", sa.Text(), nullable=False),
        sa.Column("source", sa.String(16), nullable=False, comment="llm | reference | user"),
        sa.Column("model", sa.String(200), nullable=True, comment="the LLM that wrote it"),
        sa.Column("robot", sa.JSON(), nullable=False, comment="app.controller RobotKinematics"),
        sa.Column("cases_passed", sa.Integer(), nullable=False),
        sa.Column("min_rho", sa.Float(), nullable=True, comment="lowest robustness over the cases"),
        sa.Column("created_at", UtcDateTime(), nullable=False, comment="when it was verified"),
        sa.PrimaryKeyConstraint("id", name="pk_controllers"),
        sa.UniqueConstraint("robot_key", name="uq_controllers_robot_key"),
    )


def downgrade() -> None:
    op.drop_table("controllers")
    op.drop_index("ix_plan_events_plan_id_id", table_name="plan_events")
    op.drop_table("plan_events")
    op.drop_index("ix_llm_calls_attempt_id", table_name="llm_calls")
    op.drop_index("ix_llm_calls_plan_id", table_name="llm_calls")
    op.drop_table("llm_calls")
    op.drop_table("attempts")
    op.drop_index("ix_plans_status_created_at", table_name="plans")
    op.drop_table("plans")
    op.drop_table("api_keys")
