"""Schedules a unicycle can follow along waypoints: the fastest turns in place at w_max, then drives at v_max.

The time planner's prompt shows the shortest time per leg. After the time planner fails, the cascade searches a
bounded family of schedules along the waypoints before blaming them (`search_schedules`): the fastest
(a dwell between two equal waypoints held for the longest `always` window of the spec), then later
arrivals at each waypoint, since a spec may need the robot to wait (not enter a region before a
window opens).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

from app.domain import Pose, TimedWaypoint, Waypoint
from app.scenarios import Scenario
from app.stl import Always, Eventually, Formula, Until, horizon
from app.verification import Verdict, temporal_verification

_SAME_PLACE_M = 1e-6
_SLACK = 1.1  # the fastest schedule gives each leg 10 % over its shortest time
# The search's bounds: at most this many moments named by the formula, and per waypoint this many
# later arrivals on a ladder of quarter horizons (up to twice the horizon past the earliest arrival).
_MAX_MOMENTS = 16
_LADDER_STEPS = 8


@dataclass(frozen=True)
class Leg:
    """One leg to waypoint `number` (1-based): its length, the turn before it and their shortest times."""

    number: int
    x: float
    y: float
    distance: float
    turn: float  # radians, the heading change before driving the leg
    drive_s: float
    turn_s: float

    @property
    def shortest_s(self) -> float:
        return self.drive_s + self.turn_s


def legs(start: Pose, waypoints: Sequence[Waypoint], v_max: float, w_max: float) -> list[Leg]:
    """Every leg's distance and turn from the start pose through the waypoints (zero legs keep the heading)."""
    result, x, y, heading = [], start.x, start.y, start.theta
    for number, point in enumerate(waypoints, start=1):
        distance = math.hypot(point.x - x, point.y - y)
        turn = 0.0
        if distance > _SAME_PLACE_M:
            direction = math.atan2(point.y - y, point.x - x)
            turn = abs(math.remainder(direction - heading, math.tau))
            heading = direction
        result.append(Leg(number, point.x, point.y, distance, turn, distance / v_max, turn / w_max))
        x, y = point.x, point.y
    return result


def longest_dwell_s(spec: Any) -> float:
    """The longest bounded `always` window in `spec` (0 without one): how long a dwell may need to last."""
    longest, stack = 0.0, [spec]
    while stack:
        node = stack.pop()
        if isinstance(node, Always) and node.interval is not None and node.interval.bounded:
            longest = max(longest, node.interval.hi - node.interval.lo)
        stack.extend(node.children)
    return longest


def named_moments(spec: Formula) -> list[float]:
    """The times (from t = 0) at which `spec`'s windows open and close, nested windows added up (at most
    `_MAX_MOMENTS`, the earliest), and its horizon: where a schedule's arrivals may have to be pushed."""
    moments = {horizon(spec)}
    stack: list[tuple[Formula, tuple[float, ...]]] = [(spec, (0.0,))]
    while stack:
        node, offsets = stack.pop()
        if isinstance(node, (Always, Eventually, Until)) and node.interval is not None:
            bounds = [node.interval.lo] + ([node.interval.hi] if node.interval.bounded else [])
            offsets = tuple(sorted({offset + bound for offset in offsets for bound in bounds}))[:_MAX_MOMENTS]
            moments.update(offsets)
        stack.extend((child, offsets) for child in node.children)
    return sorted(moments)[:_MAX_MOMENTS]


@dataclass(frozen=True)
class ScheduleSearch:
    """What a search of schedules along waypoints found: the fastest one and its verdict, the first
    schedule that passes temporal verification (None when none does), how many were tried and the
    latest arrival time any of them had."""

    fastest: list[TimedWaypoint]
    fastest_verdict: Verdict
    passing: list[TimedWaypoint] | None
    tried: int
    latest_s: float


def search_schedules(
    spec: Formula, scenario: Scenario, start: Pose, waypoints: Sequence[Waypoint],
    refused: Collection[tuple[tuple[float, float, float], ...]] = (),
) -> ScheduleSearch:
    """Schedules along `waypoints`, judged by temporal verification, until one passes.

    The fastest first; then waypoint by waypoint, its arrival pushed later (to the moments the spec
    names, to those moments plus the leg's time, and up a ladder of quarter horizons) with the legs
    after it at their fastest; the waypoint keeps the most robust arrival before the next one is
    pushed. Deterministic, at most 1 + 2 * _MAX_MOMENTS + _LADDER_STEPS schedules per waypoint. A
    timing in `refused` (as (x, y, t) triples) never counts as passing.
    """
    robot = scenario.robot
    dwell_s = longest_dwell_s(spec) + float(robot.dt)
    leg_times = [
        leg.shortest_s * _SLACK if leg.distance > _SAME_PLACE_M else dwell_s
        for leg in legs(start, waypoints, float(robot.v_max), float(robot.w_max))
    ]
    moments = named_moments(spec)
    step = max(horizon(spec), sum(leg_times), 1.0) / 4

    def schedule(arrivals: Sequence[float]) -> list[TimedWaypoint]:
        times, t = [], 0.0
        for index, leg_time in enumerate(leg_times):
            t = arrivals[index] if index < len(arrivals) else t + leg_time
            times.append(t)
        return [TimedWaypoint(x=p.x, y=p.y, t=round(t, 2)) for p, t in zip(waypoints, times)]

    fastest = schedule([])
    fastest_verdict = temporal_verification(spec, scenario, start, fastest)
    tried, latest = 1, fastest[-1].t if fastest else 0.0
    seen = {timing_key(fastest)}
    if fastest_verdict.passed and timing_key(fastest) not in refused:
        return ScheduleSearch(fastest, fastest_verdict, fastest, tried, latest)
    arrivals: list[float] = []
    for leg_time in leg_times:
        previous = arrivals[-1] if arrivals else 0.0
        earliest = previous + leg_time
        candidates = sorted(
            {earliest}
            | {moment for moment in moments if moment > earliest}
            | {moment + leg_time for moment in moments if moment > previous}
            | {earliest + step * rung for rung in range(1, _LADDER_STEPS + 1)}
        )
        best, best_rho = earliest, -math.inf
        for arrival in candidates:
            timed = schedule(arrivals + [arrival])
            key = timing_key(timed)
            if key in seen:
                continue
            seen.add(key)
            verdict = temporal_verification(spec, scenario, start, timed)
            tried, latest = tried + 1, max(latest, timed[-1].t)
            if verdict.passed and key not in refused:
                return ScheduleSearch(fastest, fastest_verdict, timed, tried, latest)
            if verdict.rho is not None and verdict.rho > best_rho:
                best, best_rho = arrival, verdict.rho
        arrivals.append(best)
    return ScheduleSearch(fastest, fastest_verdict, None, tried, latest)


def timing_key(timed: Sequence[TimedWaypoint]) -> tuple[tuple[float, float, float], ...]:
    """A timing as (x, y, t) triples: what tells two timings apart."""
    return tuple((p.x, p.y, p.t) for p in timed)


def tracking_facts(context: Any, timed: Sequence[TimedWaypoint], trajectory: Sequence[Any]) -> str:
    """Per leg, the planned time against the shortest one (turn included) and when and how closely the
    simulated robot reached the waypoint: what the time planner needs to re-time a failed trajectory."""
    robot = context.scenario.robot
    lines = []
    previous_t = 0.0
    points = [Waypoint(x=p.x, y=p.y) for p in timed]
    for leg, planned in zip(legs(context.start, points, float(robot.v_max), float(robot.w_max)), timed):
        given = planned.t - previous_t
        previous_t = planned.t
        line = f"- waypoint {leg.number} ({leg.x:g}, {leg.y:g}) at t = {planned.t:g} s: "
        if leg.distance > _SAME_PLACE_M:
            short = "too short" if given < leg.shortest_s else "enough"
            line += (
                f"the leg gets {given:.2f} s and needs at least {leg.shortest_s:.2f} s (turn {leg.turn:.2f} rad, "
                f"{leg.turn_s:.2f} s at w_max; drive {leg.distance:.2f} m, {leg.drive_s:.2f} s at v_max): {short}"
            )
        else:
            line += f"a wait of {given:.2f} s in place"
        if trajectory:
            closest = min(trajectory, key=lambda sample: math.hypot(sample.x - leg.x, sample.y - leg.y))
            line += (
                f"; the robot came closest ({math.hypot(closest.x - leg.x, closest.y - leg.y):.2f} m) "
                f"at t = {closest.t:.2f} s"
            )
        lines.append(line)
    return "Turns and tracking, leg by leg:\n" + "\n".join(lines) if lines else ""


def timing_is_followable(context: Any, timed: Sequence[TimedWaypoint]) -> bool:
    """Whether every leg of `timed` gets at least its shortest time, turn included: a unicycle can follow it."""
    robot = context.scenario.robot
    points = [Waypoint(x=p.x, y=p.y) for p in timed]
    previous = 0.0
    for leg, planned in zip(legs(context.start, points, float(robot.v_max), float(robot.w_max)), timed):
        if planned.t - previous < leg.shortest_s:
            return False
        previous = planned.t
    return True
