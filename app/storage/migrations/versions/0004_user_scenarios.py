"""User scenarios: `scenarios` (one per owner and name) and `scenario_versions` (immutable documents), and
the version each plan was planned on (`plans.scenario_version_id`, `scenario_version`, `scenario_hash`).

Adding a foreign key to `plans` rebuilds it on SQLite (batch mode); env.py runs the rebuild with foreign
keys off and checks them before the commit, so attempts, LLM calls and events keep their plan.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-22
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from app.storage.models import UtcDateTime

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "scenarios",
        sa.Column("id", sa.String(32), nullable=False),
        sa.Column("owner_key_id", sa.String(32), nullable=True),
        sa.Column("name", sa.String(64), nullable=False),
        sa.Column("latest_version", sa.Integer(), nullable=False, comment="the newest version's number"),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.Column("updated_at", UtcDateTime(), nullable=False),
        sa.Column("archived_at", UtcDateTime(), nullable=True),
        sa.ForeignKeyConstraint(["owner_key_id"], ["api_keys.id"], name=op.f("fk_scenarios_owner_key_id_api_keys")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_scenarios")),
        sa.UniqueConstraint("owner_key_id", "name", name=op.f("uq_scenarios_owner_key_id_name")),
    )
    op.create_table(
        "scenario_versions",
        sa.Column("id", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("scenario_id", sa.String(32), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False, comment="1, 2, ... per scenario"),
        sa.Column("document", sa.JSON(), nullable=False, comment="app.scenarios.canonical_document"),
        sa.Column("content_hash", sa.String(64), nullable=False, comment="sha256 of the canonical document JSON"),
        sa.Column("created_at", UtcDateTime(), nullable=False),
        sa.ForeignKeyConstraint(
            ["scenario_id"], ["scenarios.id"], name=op.f("fk_scenario_versions_scenario_id_scenarios")
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_scenario_versions")),
        sa.UniqueConstraint("scenario_id", "version", name=op.f("uq_scenario_versions_scenario_id_version")),
    )
    with op.batch_alter_table("plans") as batch:
        batch.add_column(sa.Column("scenario_version_id", sa.Integer(), nullable=True))
        batch.add_column(
            sa.Column("scenario_version", sa.Integer(), nullable=True, comment="the version number of a user's scenario")
        )
        batch.add_column(
            sa.Column("scenario_hash", sa.String(64), nullable=True, comment="sha256 of the canonical scenario document")
        )
        batch.create_foreign_key(
            op.f("fk_plans_scenario_version_id_scenario_versions"), "scenario_versions", ["scenario_version_id"], ["id"]
        )


def downgrade() -> None:
    with op.batch_alter_table("plans") as batch:
        batch.drop_constraint(op.f("fk_plans_scenario_version_id_scenario_versions"), type_="foreignkey")
        batch.drop_column("scenario_hash")
        batch.drop_column("scenario_version")
        batch.drop_column("scenario_version_id")
    op.drop_table("scenario_versions")
    op.drop_table("scenarios")
