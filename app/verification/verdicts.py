"""The verdicts between the planners: logical, temporal and trajectory verification.

Logical verification judges an untimed waypoint path against the *relaxed* untimed spec
(`app.stl.relax_untimed`): every path that some choice of times makes satisfy the timed spec passes,
so the task planner is never sent back for a path the time planner could have timed. `untimed` mode
is the T3 authors' bound dropping, kept to reproduce their numbers (it rejects correct paths).

Temporal verification judges timed waypoints against the timed spec on the resampled path, and each
segment's speed against the robot's v_max. Its rho is the smaller of the spec's robustness and the
worst speed margin (v_max - speed, m/s), so rho >= 0 exactly when both hold.

Trajectory verification judges a simulated trajectory (a plan's, or a controller case's) on the
densified trajectory. Each `Verdict` names the `check` that produced it; the signals come from
`app.verification.signals`.

Every verdict judges the robot that stays at its final pose when the plan ends: the signal is held to
the formula's horizon (`app.stl.hold_to_horizon`) first, so a window the plan ends before is judged on
the robot standing there, never met vacuously.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from app.domain import Check, Pose, TimedWaypoint, TrajectorySample, Waypoint
from app.scenarios import Scenario
from app.stl import Explanation, Formula, Signal, StlError, StlSignalError, explain, hold_to_horizon, robustness
from app.verification.signals import (
    checked_formula,
    path_point_samples,
    path_points,
    path_signal,
    timed_path,
    timed_path_signal,
    trajectory_signal,
)

LogicalMode = Literal["relaxed", "untimed"]

_SPEED_TOLERANCE = 1e-9
_EXPLAINED_CLAUSES = 3
MAX_PLAN_S = 3600.0


@dataclass(frozen=True)
class Verdict:
    passed: bool
    rho: float
    explanation: str
    check: Check


def logical_check(mode: LogicalMode) -> Check:
    return "logical_relaxed" if mode == "relaxed" else "logical_untimed"


def logical_spec(spec: Formula, mode: LogicalMode = "relaxed") -> Formula:
    """The untimed formula logical verification checks (spec already holds the standing rules)."""
    return checked_formula(logical_check(mode), spec)


def logical_verification(
    formula: Formula, scenario: Scenario, start: Pose, waypoints: Sequence[Waypoint], check: Check = "logical_relaxed"
) -> Verdict:
    """rho of the untimed `formula` on the densified waypoint path (index time) and, if it fails, why."""
    points = path_points(start, waypoints)
    try:
        signal = path_signal(scenario, points)
    except StlSignalError as exc:  # a path too long to sample on this map (the sample cap)
        return Verdict(False, -math.inf, f"The waypoint path cannot be checked: {exc}.", check)
    return _judge(formula, signal, check, waypoint_times=path_point_samples(signal, points))


def temporal_verification(
    formula: Formula, scenario: Scenario, start: Pose, timed_waypoints: Sequence[TimedWaypoint]
) -> Verdict:
    """Times in order, every segment within v_max, and rho of the timed `formula` on the resampled path."""
    points = timed_path(start, timed_waypoints)
    v_max = float(scenario.robot.v_max)
    problems: list[str] = []
    speed_margin = math.inf
    broken = False  # times that no motion can follow: no signal to verify the spec on
    for number, ((t0, x0, y0), (t1, x1, y1)) in enumerate(zip(points, points[1:]), start=1):
        distance = math.hypot(x1 - x0, y1 - y0)
        duration = t1 - t0
        if duration < 0:
            problems.append(f"waypoint {number} has t={t1:g} s, earlier than the previous one (t={t0:g} s)")
            speed_margin, broken = min(speed_margin, -v_max), True
            continue
        speed = distance / duration if duration > 0 else (math.inf if distance > 0 else 0.0)
        if speed > v_max + _SPEED_TOLERANCE:
            problems.append(
                f"segment {number} from ({x0:g}, {y0:g}) at t={t0:g} s to ({x1:g}, {y1:g}) at t={t1:g} s "
                f"covers {distance:.2f} m in {duration:g} s ({_speed_text(speed)}), above v_max {v_max:g} m/s; "
                f"it needs at least {distance / v_max:.2f} s"
            )
            broken = broken or math.isinf(speed)
        speed_margin = min(speed_margin, v_max - speed)
    if points[-1][0] > MAX_PLAN_S:
        problems.append(f"the last waypoint's time {points[-1][0]:g} s is beyond the longest plan ({MAX_PLAN_S:g} s)")
        speed_margin, broken = min(speed_margin, -v_max), True
    if broken:
        return Verdict(False, max(-v_max, speed_margin), "Impossible times: " + "; ".join(problems) + ".", "temporal")

    try:
        signal = timed_path_signal(scenario, points)
    except StlSignalError as exc:  # legs so fast (or a plan so long) that its samples pass the cap
        problems.append(f"the timed path cannot be checked: {exc}")
        return Verdict(False, max(-v_max, speed_margin), "Impossible times: " + "; ".join(problems) + ".", "temporal")
    spec_verdict = _judge(formula, signal, "temporal", waypoint_times=[t for t, _, _ in points])
    rho = min(spec_verdict.rho, speed_margin)
    parts = [spec_verdict.explanation] if spec_verdict.explanation else []
    if problems:
        parts.append("Too fast: " + "; ".join(problems) + ".")
    return Verdict(rho >= 0, rho, "\n".join(parts), "temporal")


def trajectory_verification(
    formula: Formula, samples: Sequence[TrajectorySample], max_step: float, limit: int = _EXPLAINED_CLAUSES
) -> Verdict:
    """rho of `formula` on a simulated trajectory densified to `max_step` and, if it fails, why."""
    try:
        return _judge(formula, trajectory_signal(samples, max_step), "trajectory", limit)
    except StlError as exc:
        return Verdict(False, -math.inf, f"the trajectory could not be checked: {exc}", "trajectory")


def judged_signal(formula: Formula, signal: Signal) -> Signal:
    """`signal` held to `formula`'s horizon: the trace every verdict here judges (raises `StlError` for a
    horizon too far to hold a trace to)."""
    return hold_to_horizon(formula, signal)


def judged_robustness(formula: Formula, signal: Signal) -> float:
    """rho of `formula` on `signal` held to the formula's horizon: the value every verdict here is given."""
    return float(robustness(formula, judged_signal(formula, signal)))


def violations(
    formula: Formula, signal: Signal, limit: int = _EXPLAINED_CLAUSES, waypoint_times: Sequence[float] | None = None
) -> Explanation:
    """Why `formula` fails on `signal` held to its horizon, worst clause first (as a failing verdict
    says): `formula` is the one the check judges (`checked_formula`); moments are named by the planner's
    waypoints at `waypoint_times` (the signal time of the start and each waypoint)."""
    return explain(formula, judged_signal(formula, signal), limit=limit, waypoint_times=waypoint_times)


def _judge(
    formula: Formula, signal: Signal, check: Check, limit: int = _EXPLAINED_CLAUSES,
    waypoint_times: Sequence[float] | None = None,
) -> Verdict:
    """The verdict of `formula` on `signal` held to its horizon; an explanation names the planner's
    waypoints at `waypoint_times`."""
    try:
        rho = judged_robustness(formula, signal)
    except StlError as exc:  # a horizon too far to hold the trace to: no plan can be judged on it
        return Verdict(False, -math.inf, f"The specification cannot be judged: {exc}", check)
    if rho >= 0:
        return Verdict(True, rho, "", check)
    return Verdict(False, rho, violations(formula, signal, limit, waypoint_times).text, check)


def _speed_text(speed: float) -> str:
    return "an instant jump" if math.isinf(speed) else f"{speed:.2f} m/s"
