"""Plans: a CHECK on status and an index for the reaper's scan of expired leases.

SQLite cannot add a CHECK constraint to an existing table, so batch mode rebuilds `plans` (copy,
drop, rename). `plans` is the parent of attempts, llm_calls and plan_events, all ON DELETE CASCADE:
env.py runs this with foreign keys off and checks them before the commit, so the rebuild keeps every
child row. On PostgreSQL this is a plain ALTER TABLE.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")


def upgrade() -> None:
    with op.batch_alter_table("plans") as batch:
        batch.create_check_constraint(
            op.f("ck_plans_status"), "status IN (" + ", ".join(f"'{s}'" for s in STATUSES) + ")"
        )
        batch.create_index(op.f("ix_plans_status_lease_expires_at"), ["status", "lease_expires_at"])


def downgrade() -> None:
    with op.batch_alter_table("plans") as batch:
        batch.drop_index(op.f("ix_plans_status_lease_expires_at"))
        batch.drop_constraint(op.f("ck_plans_status"), type_="check")
