"""Plan events: the `kind` column's comment names the `progress` kind (effort and waiting reports).

Only the comment changes (PostgreSQL keeps it; SQLite has no column comments, so there it is a no-op).

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-18
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

BEFORE = "status | stage | attempt | finished"
AFTER = "status | stage | progress | attempt | finished"


def _comment(comment: str, existing: str) -> None:
    if op.get_bind().dialect.name == "sqlite":
        return
    op.alter_column(
        "plan_events", "kind", existing_type=sa.String(16), existing_nullable=False,
        comment=comment, existing_comment=existing,
    )


def upgrade() -> None:
    _comment(AFTER, BEFORE)


def downgrade() -> None:
    _comment(BEFORE, AFTER)
