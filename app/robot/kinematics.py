"""The robot's kinematics: a unicycle with speed and turn-rate limits, stepped with Euler step dt."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class RobotKinematics(BaseModel):
    """What a controller, the simulator and the sandbox depend on; a scenario's robot adds its start pose.

    A case library and the controller cache key on exactly these fields.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: Literal["unicycle"] = "unicycle"
    dt: float = Field(gt=0, le=1)
    v_max: float = Field(gt=0)
    w_max: float = Field(gt=0)

    def kinematics(self) -> RobotKinematics:
        """These limits alone (a scenario's robot without its start pose)."""
        return RobotKinematics(kind=self.kind, dt=self.dt, v_max=self.v_max, w_max=self.w_max)

    def describe(self) -> str:
        return f"{self.kind}(dt={self.dt:g} s, v_max={self.v_max:g} m/s, w_max={self.w_max:g} rad/s)"

    def matches(self, other: RobotKinematics, tolerance: float = 1e-9) -> bool:
        return self.kind == other.kind and all(
            abs(getattr(self, name) - getattr(other, name)) <= tolerance * max(1.0, abs(getattr(self, name)))
            for name in ("dt", "v_max", "w_max")
        )
