"""The signal each verifier judges, built in one place: a waypoint path, a timed path, a trajectory.

Every check samples densely enough that no region can lie between two samples unseen: a waypoint path
or timed path at most half the scenario's thinnest region apart (`path_step`), a simulated trajectory
at most a quarter of it, and never more than `DEFAULT_MAX_STEP` (`trajectory_step`). The verifiers,
the solver's acceptance check and the replay page all read their signals from here.

`Check` names which check judged an attempt, so a replay can rebuild exactly that signal:
`logical_relaxed` (the waypoint path against the sound untimed relaxation), `logical_untimed` (the T3
authors' bound dropping), `temporal` (timed waypoints), `trajectory` (the simulated trajectory).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from app.domain import Check, Pose, TimedWaypoint, TrajectorySample, Waypoint
from app.scenarios import Scenario
from app.stl import DEFAULT_MAX_STEP, Formula, Signal, StlError, held_end, relax_untimed, untimed


_PATH_DENSITY = 0.5
_TRAJECTORY_DENSITY = 0.25

_TIME_TOLERANCE = 1e-9

TRAJECTORY_TAIL_S = 1.0  # a final trajectory is driven for the last waypoint's time plus this


def path_step(scenario: Scenario) -> float:
    """The largest distance between consecutive samples of a waypoint path or timed path."""
    return float(scenario.min_feature_size) * _PATH_DENSITY


def trajectory_step(scenario: Scenario | None) -> float:
    """The largest distance between consecutive samples of a simulated trajectory (`None`: no scenario,
    as for a controller case without one)."""
    if scenario is None:
        return DEFAULT_MAX_STEP
    return min(DEFAULT_MAX_STEP, float(scenario.min_feature_size) * _TRAJECTORY_DENSITY)


def checked_formula(check: Check, spec: Formula) -> Formula:
    """The formula `check` judges for a plan whose timed spec (with its standing rules) is `spec`."""
    if check == "logical_relaxed":
        return relax_untimed(spec)
    if check == "logical_untimed":
        return untimed(spec)
    return spec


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


def path_signal(scenario: Scenario, points: Sequence[tuple[float, float]]) -> Signal:
    """A waypoint path (the start first) in index time, densified to `path_step`."""
    return Signal.from_path(points, max_step=path_step(scenario))


def path_point_samples(signal: Signal, points: Sequence[tuple[float, float]]) -> list[float]:
    """The sample index of each path point (the start, then the waypoints) in its densified path
    (`path_signal`), so an explanation speaks of the planner's waypoint numbers. Path points are samples
    exactly, in order."""
    xs, ys = signal.variable("x"), signal.variable("y")
    found, index = [], 0
    for x, y in points:
        while index < len(xs) - 1 and not (xs[index] == x and ys[index] == y):
            index += 1
        found.append(float(index))
    return found


def timed_path_signal(scenario: Scenario, points: Sequence[tuple[float, float, float]]) -> Signal:
    """A timed path `(t, x, y)` (the start at t = 0 first) on the robot's time step, densified to `path_step`."""
    return Signal.from_timed_waypoints(points, period=float(scenario.robot.dt), max_step=path_step(scenario))


def trajectory_signal(samples: Sequence[TrajectorySample], max_step: float) -> Signal:
    """A simulated trajectory, densified so consecutive points are at most `max_step` apart. Its base
    period (what `next` steps by) stays the samples' own step, the robot's dt, not the densified one."""
    t, x, y = densified(samples, max_step)
    signal = Signal.from_samples(t, x, y)
    if len(samples) < 2:
        return signal
    return Signal(signal.t, signal.values, signal.period, base_period=samples[1].t - samples[0].t)


def held_timed_waypoints(
    formula: Formula, scenario: Scenario, start: Pose, timed_waypoints: Sequence[TimedWaypoint]
) -> list[TimedWaypoint]:
    """The timed waypoints with a last one that waits at the final position until the time `formula`'s
    verdict needs (when that is later than the last waypoint): the plan the trajectory stage drives."""
    waypoints = list(timed_waypoints)
    points = timed_path(start, waypoints)
    signal = timed_path_signal(scenario, points)
    try:
        end = held_end(formula, signal)
    except StlError:
        return waypoints  # a horizon past any trace: temporal verification has refused it already
    _, x, y = points[-1]
    if end <= float(signal.t[-1]) + _TIME_TOLERANCE:  # the judged path already reaches that far
        return waypoints
    return waypoints + [TimedWaypoint(x=x, y=y, t=round(end, 9))]


def held_trajectory(formula: Formula, samples: Sequence[TrajectorySample], max_step: float, dt: float) -> list[TrajectorySample]:
    """The trajectory with the robot waiting at its final pose (v = w = 0), one sample every `dt`, until the
    time `formula`'s verdict needs: the trajectory a plan stores is the one that was judged."""
    samples = list(samples)
    if not samples:
        return samples
    try:
        end = held_end(formula, trajectory_signal(samples, max_step))
    except StlError:
        return samples  # a horizon past any trace: the verdict says so
    last = samples[-1]
    extra = max(0, math.ceil((end - last.t) / dt - _TIME_TOLERANCE))
    held = [
        TrajectorySample(t=round(last.t + k * dt, 9), x=last.x, y=last.y, theta=last.theta, v=0.0, w=0.0)
        for k in range(1, extra + 1)
    ]
    return samples + held


def densified(samples: Sequence[TrajectorySample], max_step: float) -> tuple[list[float], list[float], list[float]]:
    """(t, x, y) on a uniform grid fine enough that consecutive points are at most `max_step` apart.

    Between two samples the Euler model moves on a straight line at constant speed, so linear
    interpolation is exactly the path the model drives; this keeps thin regions (a 0.2 m door) from
    being stepped over between two 0.1 s samples.
    """
    if len(samples) < 2:
        return [s.t for s in samples], [s.x for s in samples], [s.y for s in samples]
    longest = max(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(samples, samples[1:]))
    parts = max(1, math.ceil(longest / max_step - 1e-9))
    period = (samples[1].t - samples[0].t) / parts
    xs, ys = [], []
    for a, b in zip(samples, samples[1:]):
        for j in range(parts):
            f = j / parts
            xs.append(a.x + f * (b.x - a.x))
            ys.append(a.y + f * (b.y - a.y))
    xs.append(samples[-1].x)
    ys.append(samples[-1].y)
    start = samples[0].t
    return [start + i * period for i in range(len(xs))], xs, ys


def _same_place(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-6
