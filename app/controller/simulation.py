"""The host's simulation: requested controls -> clipped, flagged, integrated trajectory (our states only)."""

from __future__ import annotations

from collections.abc import Sequence

from pydantic import TypeAdapter

from app.domain import KinematicFlags, Pose, TrajectorySample, step_time
from app.robot import RobotKinematics, unicycle

_SLACK = 1e-9  # a request equal to the limit up to float noise is not a violation


def simulate(start: Pose, controls: Sequence[tuple[float, float]], robot: RobotKinematics) -> tuple[list[TrajectorySample], KinematicFlags]:
    """Integrate `controls` (one pair per dt, as requested) from `start`, clipping to the limits.

    Sample k is the state at t = k dt with the clipped controls applied from then; the last sample
    (after the last control) carries v = w = 0. len(result) == len(controls) + 1.
    """
    x, y, theta = start.x, start.y, start.theta
    dt, v_max, w_max = robot.dt, robot.v_max, robot.w_max
    states: list[dict[str, float]] = []
    v_exceeded = w_exceeded = 0
    worst_v = worst_w = 0.0
    for k, (v_requested, w_requested) in enumerate(controls):
        worst_v = max(worst_v, abs(v_requested) / v_max)
        worst_w = max(worst_w, abs(w_requested) / w_max)
        v_exceeded += abs(v_requested) > v_max * (1 + _SLACK)
        w_exceeded += abs(w_requested) > w_max * (1 + _SLACK)
        v, w = unicycle.clip(v_requested, v_max), unicycle.clip(w_requested, w_max)
        states.append({"t": step_time(k, dt), "x": x, "y": y, "theta": theta, "v": v, "w": w})
        x, y, theta = unicycle.advance(x, y, theta, v, w, dt)
    states.append({"t": step_time(len(controls), dt), "x": x, "y": y, "theta": theta, "v": 0.0, "w": 0.0})
    flags = KinematicFlags(
        steps=len(controls), v_exceeded=v_exceeded, w_exceeded=w_exceeded, worst_v=worst_v, worst_w=worst_w
    )
    # Validated in one call: a quarter of what constructing the samples one by one costs.
    return _SAMPLES.validate_python(states), flags


def samples_json(samples: Sequence[TrajectorySample]) -> list[dict[str, float]]:
    """The samples as JSON objects, in one call (for the trajectory attempt)."""
    return _SAMPLES.dump_python(list(samples))


_SAMPLES = TypeAdapter(list[TrajectorySample])
