"""The acceptance check the solver's stage adapters use: would the reference controller's trajectory pass?

The final trajectory check (app.controller's `drive_plan`) runs the chosen controller in the sandbox
and judges its trajectory with app.verification's `trajectory_verification`. While searching, the
solver asks the same question cheaply: it runs our own reference controller (trusted code, so
in-process) on the same unicycle and judges the spec on the same signal (`trajectory_signal`, held to
the spec's horizon), exactly as the final check does. A plan is only proposed when this passes.
"""

from __future__ import annotations

from collections.abc import Callable

from app.domain import Pose, TrajectorySample, Waypoint, step_time
from app.robot import Controller, advance, clip, step_count
from app.scenarios import Scenario
from app.stl import Formula
from app.verification import (
    TRAJECTORY_TAIL_S,
    judged_robustness,
    logical_spec,
    logical_verification,
    trajectory_signal,
    trajectory_step,
)


def reference_tracking(spec: Formula, scenario: Scenario, start: Pose) -> Callable[[list[tuple[float, float, float]]], float]:
    """`check(timed_path) -> rho` of `spec` on the reference controller's trajectory along `timed_path`."""
    robot = scenario.robot
    max_step = trajectory_step(scenario)
    dt, v_max, w_max = float(robot.dt), float(robot.v_max), float(robot.w_max)

    def check(path: list[tuple[float, float, float]]) -> float:
        waypoints = [(x, y, t) for t, x, y in path[1:]]
        if not waypoints:
            waypoints = [(start.x, start.y, 0.0)]
        controller = Controller(v_max, w_max, dt)
        x, y, theta = start.x, start.y, start.theta
        samples = []
        for k in range(step_count(waypoints[-1][2] + TRAJECTORY_TAIL_S, dt)):
            v, w = controller.control((x, y, theta), k * dt, waypoints)
            v, w = clip(float(v), v_max), clip(float(w), w_max)
            samples.append(TrajectorySample.model_construct(t=step_time(k, dt), x=x, y=y, theta=theta, v=v, w=w))
            x, y, theta = advance(x, y, theta, v, w, dt)
        samples.append(TrajectorySample.model_construct(t=step_time(len(samples), dt), x=x, y=y, theta=theta))
        return judged_robustness(spec, trajectory_signal(samples, max_step))

    return check


def stage_acceptance(
    spec: Formula, scenario: Scenario, start: Pose, logical: Formula | None = None
) -> Callable[[list[tuple[float, float, float]]], float]:
    """What the cascade will check after the solver, as one `accept`: logical verification of the untimed
    path against `logical` (the plan's `PlanContext.logical_spec`; default: the relaxed untimed spec),
    then tracking by the reference controller. Returns the failing rho."""
    tracking = reference_tracking(spec, scenario, start)
    if logical is None:
        logical = logical_spec(spec)

    def check(path: list[tuple[float, float, float]]) -> float:
        waypoints = [Waypoint(x=x, y=y) for _, x, y in path[1:]]
        verdict = logical_verification(logical, scenario, start, waypoints)
        return tracking(path) if verdict.passed else verdict.rho

    return check
