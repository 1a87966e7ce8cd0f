"""Logical and temporal verification: the STL checks between the cascade's planners.

Logical verification judges an untimed waypoint path against the *relaxed* untimed spec
(`app.stl.relax_untimed`): every path that some choice of times makes satisfy the timed spec passes,
so the task planner is never sent back for a path the time planner could have timed. `untimed` mode
is the T3 authors' bound dropping, kept to reproduce their numbers (it rejects correct paths).

Temporal verification judges timed waypoints against the timed spec on the resampled path, and each
segment's speed against the robot's v_max. Its rho is the smaller of the spec's robustness and the
worst speed margin (v_max - speed, m/s), so rho >= 0 exactly when both hold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from app.domain import Pose, TimedWaypoint, Waypoint
from app.stl import Signal, explain, relax_untimed, robustness, untimed

LogicalMode = Literal["relaxed", "untimed"]

# The verifier samples a path at most this fraction of the thinnest region apart, so no room, door or
# wall can lie between two samples unseen.
_DENSITY = 0.5
_SPEED_TOLERANCE = 1e-9
MAX_PLAN_S = 3600.0


@dataclass(frozen=True)
class Verdict:
    passed: bool
    rho: float
    explanation: str


def logical_spec(spec: Any, mode: LogicalMode = "relaxed") -> Any:
    """The untimed formula logical verification checks (spec already holds the standing rules)."""
    return relax_untimed(spec) if mode == "relaxed" else untimed(spec)


def path_points(start: Pose, waypoints: Sequence[Waypoint]) -> list[tuple[float, float]]:
    """The verified path: the start, then the subgoals (a repeated start is not a subgoal)."""
    points = [(start.x, start.y)]
    for index, point in enumerate(waypoints):
        if index == 0 and _same_place((point.x, point.y), points[0]):
            continue
        points.append((point.x, point.y))
    return points


def timed_path(start: Pose, timed_waypoints: Sequence[TimedWaypoint]) -> list[tuple[float, float, float]]:
    """The timed path: the start at t = 0, then the timed subgoals (a repeated start at t = 0 dropped)."""
    points = [(0.0, start.x, start.y)]
    for index, point in enumerate(timed_waypoints):
        if index == 0 and point.t == 0.0 and _same_place((point.x, point.y), (start.x, start.y)):
            continue
        points.append((point.t, point.x, point.y))
    return points


def logical_verification(formula: Any, scenario: Any, start: Pose, waypoints: Sequence[Waypoint]) -> Verdict:
    """rho of the untimed `formula` on the densified waypoint path (index time) and, if it fails, why."""
    points = path_points(start, waypoints)
    signal = Signal.from_path(points, max_step=verification_step(scenario))
    rho = float(robustness(formula, signal))
    if rho >= 0:
        return Verdict(True, rho, "")
    return Verdict(False, rho, explain(formula, signal, limit=3, waypoint_times=_path_point_samples(signal, points)).text)


def _path_point_samples(signal: Signal, points: Sequence[tuple[float, float]]) -> list[float]:
    """The sample index of each path point (the start, then the waypoints) in its densified path, so the
    explanation speaks of the planner's waypoint numbers. Path points are samples exactly, in order."""
    xs, ys = signal.variable("x"), signal.variable("y")
    found, index = [], 0
    for x, y in points:
        while index < len(xs) - 1 and not (xs[index] == x and ys[index] == y):
            index += 1
        found.append(float(index))
    return found


def temporal_verification(
    formula: Any, scenario: Any, start: Pose, timed_waypoints: Sequence[TimedWaypoint]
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
        return Verdict(False, max(-v_max, speed_margin), "Impossible times: " + "; ".join(problems) + ".")

    signal = Signal.from_timed_waypoints(points, period=float(scenario.robot.dt), max_step=verification_step(scenario))
    spec_rho = float(robustness(formula, signal))
    rho = min(spec_rho, speed_margin)
    parts = []
    if spec_rho < 0:
        parts.append(explain(formula, signal, limit=3, waypoint_times=[t for t, _, _ in points]).text)
    if problems:
        parts.append("Too fast: " + "; ".join(problems) + ".")
    return Verdict(rho >= 0, rho, "\n".join(parts))


def verification_step(scenario: Any) -> float:
    """The largest distance between consecutive samples of a waypoint path or timed path the logical and
    temporal verifiers check (the solver and the replay page recompute robustness on the same signal)."""
    return float(scenario.min_feature_size) * _DENSITY


def _same_place(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-6


def _speed_text(speed: float) -> str:
    return "an instant jump" if math.isinf(speed) else f"{speed:.2f} m/s"
