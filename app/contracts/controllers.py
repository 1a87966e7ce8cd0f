"""The controller cache seam: verified controllers kept between plans (and restarts), one per robot model.

`app.controller` keeps them in files (`FileControllerCache`), `app.storage` in the database
(`DatabaseControllerCache`); the trajectory stage reads and writes through `ControllerCache`.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Protocol

from pydantic import BaseModel, ConfigDict, Field

from app.robot import RobotKinematics


class CachedController(BaseModel):
    """A controller that passed motional verification for one robot model."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    key: str
    code: str
    robot: RobotKinematics
    source: str = Field(description='"llm", "reference" or "user"')
    model: str | None = None
    cases_passed: int = 0
    min_rho: float | None = None
    verified_at: datetime = Field(default_factory=lambda: datetime.now(timezone.utc))


class ControllerCache(Protocol):
    """Where verified controllers are kept between plans (and restarts)."""

    def get(self, key: str) -> CachedController | None: ...

    def put(self, entry: CachedController) -> None: ...
