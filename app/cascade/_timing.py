"""The fastest schedule a unicycle can follow along waypoints: turn in place at w_max, then drive at v_max.

The time planner's prompt shows it per leg; after the time planner fails, the cascade checks the
waypoints with it before blaming them (a dwell between two equal waypoints is held for the longest
`always` window of the spec).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from app.domain import Pose, TimedWaypoint, Waypoint
from app.stl import Always

_SAME_PLACE_M = 1e-6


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


def fastest_schedule(
    start: Pose, waypoints: Sequence[Waypoint], v_max: float, w_max: float, dwell_s: float = 0.0, slack: float = 1.1
) -> list[TimedWaypoint]:
    """Each leg at `slack` times its shortest time (turn and drive); a repeated waypoint `dwell_s` later."""
    timed, t = [], 0.0
    for leg in legs(start, waypoints, v_max, w_max):
        t += leg.shortest_s * slack if leg.distance > _SAME_PLACE_M else dwell_s
        timed.append(TimedWaypoint(x=leg.x, y=leg.y, t=round(t, 2)))
    return timed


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
