"""Alembic environment: one transaction around the whole upgrade, batch mode, foreign keys handled.

- The URL comes from `sqlalchemy.url` when the caller set it (app.storage.migrate does), else from the
  service settings, so migrations and the service always agree on the database.
- SQLite: foreign keys are switched off on the connection before the transaction (the pragma is a
  no-op inside one): a batch rebuild of a parent table would otherwise delete the rows of every
  `ON DELETE CASCADE` child. `PRAGMA foreign_key_check` runs before the commit and any violation
  rolls the whole upgrade back. DDL is transactional on both databases, so a failed migration leaves
  nothing behind.
- PostgreSQL: a transaction-scoped advisory lock serialises concurrent upgrades (SQLite's
  BEGIN IMMEDIATE already does).
"""

from logging.config import fileConfig

from alembic import context
from sqlalchemy import text

from app.core.config import Settings
from app.storage.db import create_database_engine
from app.storage.models import Base

MIGRATION_LOCK_ID = 0x7433_6D69  # "t3mi"


class ForeignKeyViolation(RuntimeError):
    """A migration left rows whose parent is missing; the upgrade was rolled back."""


def run_migrations_online() -> None:
    url = context.config.get_main_option("sqlalchemy.url") or Settings().sqlalchemy_url
    engine = create_database_engine(url, foreign_keys=False)
    try:
        with engine.connect() as connection:
            context.configure(
                connection=connection,
                target_metadata=Base.metadata,
                render_as_batch=True,
                transactional_ddl=True,
                compare_server_default=True,
            )
            with context.begin_transaction():
                if connection.dialect.name == "postgresql":
                    connection.execute(text("SELECT pg_advisory_xact_lock(:id)"), {"id": MIGRATION_LOCK_ID})
                context.run_migrations()
                if connection.dialect.name == "sqlite":
                    violations = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                    if violations:
                        raise ForeignKeyViolation(
                            f"migration left {len(violations)} rows without their parent "
                            f"(table, rowid, parent, fk index): {violations[:5]}; rolled back"
                        )
    finally:
        engine.dispose()


# The alembic command line gets alembic.ini's logging; `t3 migrate` keeps the service's (see app.storage.migrate).
if context.config.config_file_name and context.config.attributes.get("configure_logger", True):
    fileConfig(context.config.config_file_name, disable_existing_loggers=False)
if context.is_offline_mode():
    raise SystemExit("T3 migrations run online only: `t3 migrate`")
run_migrations_online()
