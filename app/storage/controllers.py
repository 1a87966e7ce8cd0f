"""The database controller cache: `app.contracts.ControllerCache` backed by the `controllers` table.

One row per robot-model key (the key hashes kinematics, limits, simulator version and case library,
so a controller verified against another library is never reused). `put` replaces the row of its key;
concurrent workers putting the same key leave one row (an upsert, on SQLite and PostgreSQL).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite

from app.contracts.controllers import CachedController
from app.storage.db import Database
from app.storage.models import CachedController as ControllerRow
from app.storage.models import new_id

_REPLACED = ("code", "source", "model", "robot", "cases_passed", "min_rho", "created_at")


class DatabaseControllerCache:
    def __init__(self, db: Database) -> None:
        self._db = db

    def get(self, key: str) -> CachedController | None:
        with self._db.read() as session:
            row = session.scalars(select(ControllerRow).where(ControllerRow.robot_key == key)).first()
        if row is None:
            return None
        return CachedController(
            key=row.robot_key, code=row.code, robot=row.robot, source=row.source, model=row.model,
            cases_passed=row.cases_passed, min_rho=row.min_rho, verified_at=row.created_at,
        )

    def put(self, entry: CachedController) -> None:
        values = dict(
            id=new_id(), robot_key=entry.key, code=entry.code, source=entry.source, model=entry.model,
            robot=entry.robot.model_dump(mode="json"), cases_passed=entry.cases_passed, min_rho=entry.min_rho,
            created_at=entry.verified_at,
        )
        dialect = postgresql if self._db.engine.dialect.name == "postgresql" else sqlite
        statement = dialect.insert(ControllerRow).values(**values)
        statement = statement.on_conflict_do_update(
            index_elements=[ControllerRow.robot_key], set_={name: statement.excluded[name] for name in _REPLACED}
        )
        with self._db.write() as session:
            session.execute(statement)
