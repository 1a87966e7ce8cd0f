"""Liveness and readiness probes."""

from alembic.runtime.migration import MigrationContext
from fastapi import APIRouter, Request
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError

from app.api.deps import DatabaseDep, SettingsDep
from app.api.problems import Problem, problem_responses
from app.api.schemas import HealthPublic

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz() -> HealthPublic:  # async: no I/O, so no thread-pool hop
    """The process is alive."""
    return HealthPublic(status="ok")


@router.get("/readyz", responses=problem_responses(503))
def readyz(request: Request, database: DatabaseDep, settings: SettingsDep) -> HealthPublic:
    """The database is reachable and migrated to the newest revision; `detail.sandbox` says how generated
    controllers are isolated here (`seccomp+rlimits` alone, without bubblewrap, comes with a warning)."""
    head = request.app.state.migration_head
    try:
        with database.engine.connect() as connection:
            connection.execute(text("SELECT 1"))
            current = MigrationContext.configure(connection).get_current_revision()
    except SQLAlchemyError as exc:
        raise Problem(
            503, "database-unreachable", f"The database cannot be reached: {type(exc).__name__}.", title="Not ready"
        ) from None
    if current != head:
        raise Problem(
            503,
            "database-not-migrated",
            f"The database is at revision {current or 'none'}, the code expects {head}: run `t3 migrate`.",
            title="Not ready",
            revision=current,
            head=head,
        )
    isolation, warning = request.app.state.sandbox_isolation()
    sandbox = {"isolation": isolation, "bubblewrap": settings.sandbox_bubblewrap, "warning": warning}
    return HealthPublic(
        status="ready", detail={"revision": current, "database": database.engine.dialect.name, "sandbox": sandbox}
    )
