"""Transaction-scoped locks that serialise a check and the write that depends on it.

On SQLite every write transaction already holds the database's one write lock (BEGIN IMMEDIATE), so
these are no-ops there. On PostgreSQL, under READ COMMITTED, two transactions that each count rows and
then insert can both count before either inserts: a per-key quota would admit more than its limit. An
advisory lock taken first makes them take turns; it is released when the transaction ends.
"""

from sqlalchemy import text
from sqlalchemy.orm import Session

# The first key of two-key advisory locks taken here, so they cannot collide with other users' locks.
_QUOTA_LOCK_CLASS = 0x7433  # "t3"


def lock_quota_of(session: Session, owner: str) -> None:
    """Hold `owner`'s quota lock until `session`'s transaction ends: counts read after it include every
    plan another transaction holding it has committed."""
    if session.get_bind().dialect.name != "postgresql":
        return
    session.execute(text("SELECT pg_advisory_xact_lock(:class_id, hashtext(:owner))"), {"class_id": _QUOTA_LOCK_CLASS, "owner": owner})
