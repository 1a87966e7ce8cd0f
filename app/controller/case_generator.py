"""The generated case library: the typical situations of motional verification, sized to one robot and map.

`load_case_library(robot, folder, scenario=...)` is the library verification uses: a pinned case file
when `folder` holds one for exactly these limits, else `generate_case_library(robot, CaseMap.of(scenario))`.

`generate_case_library(robot, case_map)` lays out the same kinds of case as the hand-written library
(coverage tags `sharp_turn`, `reversal`, `dwell`, `tight_deadline`, `long_leg`, `facing_away`,
`obstacle`) for any unicycle limits: a leg is about one second at full speed (three for a long leg),
kept within the map (0.3 and 0.9 of its shorter side) and at least 0.6 m and four steps long; the
reach boxes (half-size leg / 12, 5 to 25 cm) and lanes (leg / 10, 10 to 30 cm) follow the leg.

Timing. A leg needs what it takes to turn in place from the previous leg's heading and drive at full
speed, each rounded up to whole steps: turn / w_max + distance / v_max. A relaxed (brisk) waypoint's
time is the previous one's plus that need times 1.3 (1.1) plus 3 (2) steps dt. A tight waypoint's
time is the later of its share by distance of the full-speed time plus 2 dt (the times a time
planner blind to turns would give) and 2 dt after a controller that waits at each waypoint until its
time, turning toward the next leg meanwhile, gets there; so a tight case needs that pre-turning (a
controller that turns only once a waypoint is due is late), but no more. The 120 degree corner case
leaves its first waypoint at once (its time is that controller's arrival plus 1 dt, no share), when
its short leg spans two full-speed steps: a controller that then races the short leg with its heading
still off circles its end. Every case is feasible with the margin its description states (the least
time to spare on any leg for such a controller).

Where. The general cases are written in x and y and centred in the map's bounds (or a 10 m square
without a map): they judge the controller, not the map, so their specs name no region. The obstacle
cases are two synthetic ones (boxes beside and inside the path, as inequalities) and, with a map,
up to two on its own obstacles and walls: a leg along the side of one and a left turn around one of
its corners (among the 24 largest), each in free space (clear of every other obstacle and wall by 0.9
lane widths and of the bounds by a reach box), avoiding the nearby regions by `in(Name)`; the
regions' geometry travels in the case.

Bounded: at most `MAX_LIBRARY_STEPS` simulated steps and 600 s per case; a robot whose cases would not
fit (a tiny dt, a very slow turn) gets a `CaseLibraryError` saying which bound and by how much.
Deterministic (the same robot and map give the same cases), cached per (robot, map) in the process.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import shapely

from app.controller.cases import CaseLibrary, CaseLibraryError, CaseRegion, ControllerCase, list_case_libraries
from app.robot import RobotKinematics
from app.scenarios import SOLID_KINDS, Box, Scenario

MAX_LIBRARY_STEPS = 50_000
MAX_CASE_S = 600.0
_LEG_S = 1.0
_LONG_LEG_S = 3.0
_MIN_LEG_M = 0.6
_MIN_LEG_STEPS = 4
_MAP_FREE_FRAME = (0.0, 10.0, 0.0, 10.0)
_AVOIDED_REGIONS = 6  # the nearest blocked regions a map case's spec names
_CANDIDATE_REGIONS = 24  # the largest blocked regions a map case may run beside (bounds the search)


@dataclass(frozen=True)
class CaseMap:
    """What the generator reads of a map: its bounds and the regions a robot must never enter."""

    name: str
    bounds: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
    blocked: tuple[CaseRegion, ...] = ()

    @classmethod
    def of(cls, scenario: Scenario) -> CaseMap:
        blocked = []
        for region in sorted(scenario.regions, key=lambda region: region.name):
            if region.kind not in SOLID_KINDS:
                continue
            if isinstance(region.shape, Box):
                blocked.append(CaseRegion(name=region.name, box=tuple(region.shape.as_list())))
            else:
                blocked.append(CaseRegion(name=region.name, polygon=tuple(map(tuple, region.shape.vertices))))
        bounds = scenario.bounds
        return cls(scenario.name, (bounds.x_min, bounds.x_max, bounds.y_min, bounds.y_max), tuple(blocked))


@dataclass(frozen=True)
class Pace:
    """How much time a leg gets beyond what it needs: `factor` of it plus `steps` time steps after the
    previous waypoint's time (`accumulates`), or, tight, the timing the module docstring describes."""

    name: str
    factor: float
    steps: int
    accumulates: bool = True
    by_distance: bool = True
    first_steps: int | None = None  # the first leg's steps, when not `steps`


RELAXED = Pace("relaxed", 0.3, 3)
BRISK = Pace("brisk", 0.1, 2)
TIGHT = Pace("tight", 0.0, 2, accumulates=False)
AT_ONCE = Pace("tight", 0.0, 2, accumulates=False, by_distance=False, first_steps=1)


@dataclass(frozen=True)
class _Scale:
    leg: float
    long_leg: float
    reach: float  # half-size of the box around a waypoint
    lane: float  # half-width of a lane, and the clearance beside an obstacle
    settle: float
    hold: float
    dwell: float
    step: float  # the distance one full-speed step covers

    @classmethod
    def of(cls, robot: RobotKinematics, frame: tuple[float, float, float, float]) -> _Scale:
        side = min(frame[1] - frame[0], frame[3] - frame[2])
        leg = max(min(robot.v_max * _LEG_S, 0.3 * side), _MIN_LEG_M, _MIN_LEG_STEPS * robot.v_max * robot.dt)
        long_leg = max(min(robot.v_max * _LONG_LEG_S, 0.9 * side), 2 * leg)
        return cls(
            leg=leg, long_leg=long_leg, reach=_clamp(leg / 12, 0.05, 0.25), lane=_clamp(leg / 10, 0.1, 0.3),
            settle=max(0.3, 3 * robot.dt), hold=max(0.7, 5 * robot.dt), dwell=max(2.0, 5 * robot.dt),
            step=robot.v_max * robot.dt,
        )


@dataclass(frozen=True)
class _Stop:
    x: float
    y: float
    dwell: float | None = None  # hold at the previous position this long instead of moving


@dataclass(frozen=True)
class _Layout:
    """A case before timing: where it starts, where it goes, and what it must keep out of."""

    name: str
    covers: tuple[str, ...]
    what: str
    start: tuple[float, float, float]
    stops: tuple[_Stop, ...]
    pace: Pace
    lanes: tuple[tuple[str, float, float], ...] = ()  # ("x" or "y", low, high) held throughout
    avoid_boxes: tuple[tuple[float, float, float, float], ...] = ()
    avoid_regions: tuple[CaseRegion, ...] = ()
    on_map: bool = False  # in the map's own coordinates (not moved to the frame's centre)

    def points(self) -> list[tuple[float, float]]:
        corners = [(b[0], b[2]) for b in self.avoid_boxes] + [(b[1], b[3]) for b in self.avoid_boxes]
        return [self.start[:2], *((stop.x, stop.y) for stop in self.stops), *corners]

    def rounded(self) -> _Layout:
        """Positions to the millimetre and the heading to 1e-4 rad, as the case writes them (and is timed on)."""
        return replace(
            self,
            start=(_round(self.start[0]), _round(self.start[1]), round(self.start[2], 4)),
            stops=tuple(replace(stop, x=_round(stop.x), y=_round(stop.y)) for stop in self.stops),
        )

    def moved(self, dx: float, dy: float) -> _Layout:
        lanes = tuple((axis, low + (dx if axis == "x" else dy), high + (dx if axis == "x" else dy)) for axis, low, high in self.lanes)
        return replace(
            self,
            start=(self.start[0] + dx, self.start[1] + dy, self.start[2]),
            stops=tuple(replace(stop, x=stop.x + dx, y=stop.y + dy) for stop in self.stops),
            lanes=lanes,
            avoid_boxes=tuple((b[0] + dx, b[1] + dx, b[2] + dy, b[3] + dy) for b in self.avoid_boxes),
        )


def load_case_library(
    robot: RobotKinematics, folder: Path | str | None = None, *, scenario: Scenario | None = None
) -> CaseLibrary:
    """The case library motional verification uses for `robot` (a scenario's robot or bare kinematics).

    A file in `folder` (when given) whose robot has exactly these dt, v_max and w_max pins the cases;
    otherwise they are generated for these limits and `scenario`'s map (map-free without one), which
    never fails for lack of a file. `CaseLibraryError`: an invalid case file, or limits whose cases would
    exceed the generator's bounds (the message says which).
    """
    kinematics = robot.kinematics()
    if folder is not None:
        pinned = _pinned_library(kinematics, str(Path(folder)))
        if pinned is not None:
            return pinned
    return generate_case_library(kinematics, CaseMap.of(scenario) if scenario is not None else None)


@functools.lru_cache(maxsize=32)
def _pinned_library(kinematics: RobotKinematics, folder: str) -> CaseLibrary | None:
    for library in list_case_libraries(folder):
        if library.robot.matches(kinematics):
            return library
    return None


def generate_case_library(robot: RobotKinematics, case_map: CaseMap | None = None) -> CaseLibrary:
    """The generated cases for `robot`'s limits on `case_map` (map-free without one); cached per pair."""
    return _generated(robot.kinematics(), case_map)


@functools.lru_cache(maxsize=64)
def _generated(robot: RobotKinematics, case_map: CaseMap | None) -> CaseLibrary:
    frame = case_map.bounds if case_map is not None else _MAP_FREE_FRAME
    scale = _Scale.of(robot, frame)
    layouts = [_centred(layout, frame) for layout in _general_layouts(scale)]
    if case_map is not None:
        layouts += _map_layouts(case_map, scale)
    cases = [_timed_case(layout, robot, scale) for layout in layouts]
    steps = sum(math.ceil(case.duration / robot.dt) for case in cases)
    if steps > MAX_LIBRARY_STEPS:
        raise CaseLibraryError(
            f"the generated cases for {robot.describe()} would take {steps:,} simulated steps, more than the "
            f"{MAX_LIBRARY_STEPS:,} a case library may (dt is too small for legs of {scale.leg:.3g} m at "
            f"{robot.v_max:g} m/s); pin a smaller library for this robot with a case file"
        )
    where = f"the map of scenario '{case_map.name}'" if case_map is not None else "a map-free 10 m frame"
    return CaseLibrary(robot=robot, cases=tuple(cases), generated_for=f"{robot.describe()} on {where}")


# --- the layouts ---------------------------------------------------------------------------------


def _general_layouts(s: _Scale) -> list[_Layout]:
    leg, long_leg, lane = s.leg, s.long_leg, s.lane
    a = 2 * leg / 3
    far = 4 * leg / 3
    diagonal = long_leg / math.sqrt(2)
    thick = leg / 4
    corner = far
    short = math.hypot(0.13 * leg, 0.23 * leg)
    # Leaving the first corner at once (1 dt to spare) is what makes a controller reach the short leg's end
    # at an angle and at speed; it needs a short leg of two full-speed steps or more to land on.
    corner_pace = AT_ONCE if short >= 2 * s.step else TIGHT
    return [
        _Layout("long_leg_full_speed", ("long_leg",), f"{long_leg:.3g} m straight at full speed inside a lane",
                (0, 0, 0), (_Stop(long_leg, 0),), TIGHT, lanes=(("y", -lane, lane),)),
        _Layout("long_diagonal_full_speed", ("long_leg",), f"a {long_leg:.3g} m diagonal leg",
                (0, 0, math.pi / 4), (_Stop(diagonal, diagonal),), BRISK),
        _Layout("facing_away_start", ("facing_away",), "starts facing the opposite way: turn in place, then the leg",
                (0, 0, math.pi), (_Stop(leg, 0),), BRISK),
        _Layout("facing_away_diagonal", ("facing_away", "tight_deadline"), "starts facing 135 degrees away from its goal",
                (0, 0, -math.pi / 4), (_Stop(-a, a),), TIGHT),
        _Layout("right_angle_turn", ("sharp_turn",), "a leg, a 90 degree left turn, a leg",
                (0, 0, 0), (_Stop(leg, 0), _Stop(leg, leg)), RELAXED),
        _Layout("acute_turn", ("sharp_turn",), "a 146 degree turn back to the upper left",
                (0, 0, 0), (_Stop(far, 0), _Stop(far / 4, a)), RELAXED),
        _Layout("zigzag", ("sharp_turn",), "four legs with alternating 90 degree turns",
                (0, 0, 0), (_Stop(a, a), _Stop(2 * a, 0), _Stop(3 * a, a), _Stop(4 * a, 0)), RELAXED),
        _Layout("reversal", ("reversal",), "out and straight back along the same line",
                (0, 0, 0), (_Stop(far, 0), _Stop(0, 0)), RELAXED, lanes=(("y", -lane, lane),)),
        _Layout("reversal_shuttle", ("reversal", "tight_deadline"),
                "a leg out, then two half-leg shuttles, each after a 180 degree turn",
                (0, 0, 0), (_Stop(leg, 0), _Stop(leg / 2, 0), _Stop(leg, 0)), TIGHT),
        _Layout("dwell_at_point", ("dwell",), f"reach a point, stay there {s.dwell:g} s, then go on",
                (0, 0, 0), (_Stop(leg, 0), _Stop(leg, 0, s.dwell), _Stop(leg, leg)), RELAXED),
        _Layout("wait_at_start", ("dwell",), f"stay at the start for {s.dwell:g} s before leaving",
                (0, 0, 0), (_Stop(0, 0, s.dwell), _Stop(leg, 0)), RELAXED),
        _Layout("tight_deadline_straight", ("tight_deadline", "long_leg"), "one leg at full speed with little to spare",
                (0, 0, 0), (_Stop(1.1 * leg, 0),), TIGHT),
        _Layout("tight_deadline_after_turn", ("tight_deadline", "sharp_turn"), "a 90 degree turn between two legs",
                (0, 0, 0), (_Stop(leg, 0), _Stop(leg, leg)), TIGHT),
        _Layout("corner_120_at_speed", ("sharp_turn", "tight_deadline"),
                "a leg at full speed, 60 degrees left onto a short leg, reaching its end at an angle, then a 120 degree corner",
                (0, 0, 0), (_Stop(leg, 0), _Stop(leg + 0.13 * leg, 0.23 * leg), _Stop(leg / 3, 0.23 * leg)), corner_pace),
        _Layout("obstacle_corridor", ("obstacle", "long_leg"), f"a lane {2 * lane:.2g} m wide between two obstacles",
                (0, 0, 0), (_Stop(long_leg, 0),), BRISK,
                avoid_boxes=((long_leg / 4, long_leg / 2, lane, lane + thick),
                             (long_leg / 2, 3 * long_leg / 4, -lane - thick, -lane))),
        _Layout("obstacle_inside_corner", ("obstacle", "sharp_turn"),
                f"a 90 degree turn around an obstacle {lane:.2g} m inside the corner",
                (0, 0, 0), (_Stop(corner, 0), _Stop(corner, corner)), RELAXED,
                avoid_boxes=((corner / 8, corner - lane, lane, corner - corner / 8),)),
    ]


def _centred(layout: _Layout, frame: tuple[float, float, float, float]) -> _Layout:
    xs, ys = zip(*layout.points())
    dx = (frame[0] + frame[1]) / 2 - (min(xs) + max(xs)) / 2
    dy = (frame[2] + frame[3]) / 2 - (min(ys) + max(ys)) / 2
    return layout.moved(dx, dy)


class _Free:
    """The free space of a map for a case path: inside the bounds by a reach box, clear of blocked regions."""

    def __init__(self, case_map: CaseMap, scale: _Scale) -> None:
        self.case_map = case_map
        self.scale = scale
        self.geometries = {region.name: _geometry(region) for region in case_map.blocked}
        x0, x1, y0, y1 = case_map.bounds
        self.inside = shapely.box(x0, y0, x1, y1).buffer(-scale.reach, join_style="mitre")
        self.keep_out = [g.buffer(0.9 * scale.lane) for g in self.geometries.values()]
        self.tree = shapely.STRtree(self.keep_out)

    def piece(self, a: tuple[float, float], b: tuple[float, float], through: tuple[float, float]) -> tuple[float, float] | None:
        """The free stretch of segment a-b that contains `through`, as distances from a (None if blocked)."""
        line = shapely.LineString([a, b])
        point = shapely.Point(through)
        near = [self.keep_out[index] for index in self.tree.query(line)]
        if not self.inside.covers(point) or any(area.intersects(point) for area in near):
            return None
        free = line.intersection(self.inside)
        if near:
            free = free.difference(shapely.unary_union(near))
        for part in getattr(free, "geoms", [free]):
            if part.geom_type == "LineString" and part.distance(point) < 1e-9:
                ends = sorted(line.project(shapely.Point(c)) for c in (part.coords[0], part.coords[-1]))
                return ends[0], ends[1]
        return None

    def nearby(self, path: Sequence[tuple[float, float]], target: str) -> tuple[CaseRegion, ...]:
        """The target and the other blocked regions nearest the path (within a leg), nearest first."""
        line = shapely.LineString(path)
        by_name = {region.name: region for region in self.case_map.blocked}
        near = sorted(
            (line.distance(g), name) for name, g in self.geometries.items() if name != target and line.distance(g) <= self.scale.leg
        )
        names = [target, *(name for _, name in near[: _AVOIDED_REGIONS - 1])]
        return tuple(by_name[name] for name in names)


def _map_layouts(case_map: CaseMap, s: _Scale) -> list[_Layout]:
    """A leg along a blocked region's side and a left turn around one of its corners, where they fit."""
    if not case_map.blocked:
        return []
    free = _Free(case_map, s)
    passes, corners = [], []
    largest = sorted(case_map.blocked, key=lambda region: (-free.geometries[region.name].area, region.name))
    for order, region in enumerate(largest[:_CANDIDATE_REGIONS]):
        geometry = free.geometries[region.name]
        for index, side in enumerate(_sides(geometry.bounds)):
            found = _pass_along(free, side, s)
            if found is not None and geometry.distance(shapely.LineString(found)) <= 1.5 * s.lane:
                passes.append((-round(_length(found), 6), order, index, region.name, found))
            found = _turn_around(free, side, _sides(geometry.bounds)[(index + 1) % 4], s)
            if found is not None and geometry.distance(shapely.LineString(found)) <= 1.5 * s.lane:
                shortest = min(_length(found[:2]), _length(found[1:]))
                corners.append((-round(shortest, 6), order, index, region.name, found))
    layouts = []
    if passes:
        *_, name, (a, b) = min(passes)
        layouts.append(_Layout(
            "map_obstacle_pass", ("obstacle", "long_leg"),
            f"{_length((a, b)):.3g} m along {name}, {s.lane:.2g} m clear of it, on the map",
            (*a, math.atan2(b[1] - a[1], b[0] - a[0])), (_Stop(*b),), BRISK,
            avoid_regions=free.nearby((a, b), name), on_map=True,
        ))
    if corners:
        *_, name, (a, q, b) = min(corners)
        layouts.append(_Layout(
            "map_obstacle_corner", ("obstacle", "sharp_turn"),
            f"a 90 degree left turn around a corner of {name}, {s.lane:.2g} m clear of it, on the map",
            (a[0], a[1], math.atan2(q[1] - a[1], q[0] - a[0])), (_Stop(*q), _Stop(*b)), RELAXED,
            avoid_regions=free.nearby((a, q, b), name), on_map=True,
        ))
    return layouts


_Side = tuple[tuple[float, float], tuple[float, float], tuple[float, float]]  # start, end, outward normal


def _sides(bounds: tuple[float, float, float, float]) -> list[_Side]:
    """A bounding box's sides counter-clockwise (bottom, right, top, left)."""
    x0, y0, x1, y1 = bounds
    return [((x0, y0), (x1, y0), (0, -1)), ((x1, y0), (x1, y1), (1, 0)), ((x1, y1), (x0, y1), (0, 1)), ((x0, y1), (x0, y0), (-1, 0))]


def _pass_along(free: _Free, side: _Side, s: _Scale) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """The longest free leg (up to a long leg) on the line a lane width outside `side`, centred on the side."""
    (ax, ay), (bx, by), (nx, ny) = side
    length = math.hypot(bx - ax, by - ay)
    dx, dy = (bx - ax) / length, (by - ay) / length
    ox, oy = ax + s.lane * nx, ay + s.lane * ny
    reach = s.long_leg
    start = (ox - reach * dx, oy - reach * dy)
    middle = (ox + length / 2 * dx, oy + length / 2 * dy)
    stretch = free.piece(start, (ox + (length + reach) * dx, oy + (length + reach) * dy), middle)
    if stretch is None:
        return None
    low, high = stretch
    span = min(high - low, s.long_leg)
    if span < max(s.leg / 2, 8 * s.reach):
        return None
    centre = _clamp(reach + length / 2, low + span / 2, high - span / 2)
    a = (start[0] + (centre - span / 2) * dx, start[1] + (centre - span / 2) * dy)
    b = (start[0] + (centre + span / 2) * dx, start[1] + (centre + span / 2) * dy)
    return a, b


def _turn_around(free: _Free, side: _Side, next_side: _Side, s: _Scale):
    """Along `side` to the point a lane width off its end corner, then left along `next_side` (None if blocked)."""
    (ax, ay), (bx, by), (nx, ny) = side
    length = math.hypot(bx - ax, by - ay)
    dx, dy = (bx - ax) / length, (by - ay) / length
    ex, ey = -nx, -ny  # the next side runs against this side's outward normal
    corner = (bx + s.lane * (nx + dx), by + s.lane * (ny + dy))
    longest = 4 * s.leg / 3
    before = free.piece((corner[0] - longest * dx, corner[1] - longest * dy), corner, corner)
    after = free.piece(corner, (corner[0] + longest * ex, corner[1] + longest * ey), corner)
    if before is None or after is None:
        return None
    first, second = longest - before[0], after[1]
    if min(first, second) < max(s.leg / 3, 6 * s.reach):
        return None
    a = (corner[0] - first * dx, corner[1] - first * dy)
    b = (corner[0] + second * ex, corner[1] + second * ey)
    return a, corner, b


# --- timing and text ------------------------------------------------------------------------------


def _timed_case(layout: _Layout, robot: RobotKinematics, s: _Scale) -> ControllerCase:
    layout = layout.rounded()
    times, spare = _waypoint_times(layout, robot)
    x, y = layout.start[:2]
    t = 0.0
    clauses, waypoints = [], []
    for stop, end in zip(layout.stops, times):
        if stop.dwell is not None:
            clauses.append(f"always[{_num(t)}, {_num(end)}] {_box(x, y, s.reach)}")
        else:
            clauses.append(f"eventually[{_num(t)}, {_num(end)}] {_box(stop.x, stop.y, s.reach)}")
            x, y = stop.x, stop.y
        waypoints.append((x, y, end))
        t = end
    duration = _time(t + s.settle + s.hold)
    if duration > MAX_CASE_S:
        raise CaseLibraryError(
            f"the generated case {layout.name} for {robot.describe()} would last {duration:g} s, more than the "
            f"{MAX_CASE_S:g} s a case may (w_max is too small for its turns); pin a case file for this robot"
        )
    clauses.append(f"always[{_num(_time(t + s.settle))}, {_num(duration)}] {_box(x, y, s.reach)}")
    keep = [f"always ({axis} > {_num(low)} and {axis} < {_num(high)})" for axis, low, high in layout.lanes]
    keep += [f"always not (x > {_num(b[0])} and x < {_num(b[1])} and y > {_num(b[2])} and y < {_num(b[3])})" for b in layout.avoid_boxes]
    if layout.avoid_regions:
        keep.append("always not (" + " or ".join(f"in({region.name})" for region in layout.avoid_regions) + ")")
    margin = f"{layout.pace.name}: at least {_num(min(spare))} s to spare on each leg" if spare else layout.pace.name
    return ControllerCase(
        name=layout.name, covers=layout.covers, description=f"{layout.what} ({margin})",
        regions=layout.avoid_regions,
        start=layout.start, waypoints=tuple(waypoints), duration=duration, spec=" and ".join(keep + clauses),
    )


def _steps(seconds: float, robot: RobotKinematics) -> float:
    """`seconds` rounded up to whole time steps."""
    return math.ceil(seconds / robot.dt - 1e-9) * robot.dt


def _waypoint_times(layout: _Layout, robot: RobotKinematics) -> tuple[list[float], list[float]]:
    """(time of each stop, seconds to spare on each leg) at the layout's pace; see the module docstring.

    `arrival` follows a controller that turns in place, drives at full speed, and waits at each waypoint
    until its time, turning toward the next leg meanwhile (what a tight deadline needs).
    """
    pace = layout.pace
    point, heading = layout.start[:2], layout.start[2]
    legs, travelled = [], 0.0
    for stop in layout.stops:
        distance = math.hypot(stop.x - point[0], stop.y - point[1])
        direction = math.atan2(stop.y - point[1], stop.x - point[0]) if distance > 0 else heading
        turn = abs(_wrap(direction - heading)) if stop.dwell is None else 0.0
        travelled += distance
        legs.append((stop.dwell, distance, turn, travelled))
        point, heading = (stop.x, stop.y), direction
    full_speed = sum(
        dwell if dwell is not None else _steps(turn / robot.w_max, robot) + _steps(distance / robot.v_max, robot)
        for dwell, distance, turn, _ in legs
    )
    total = full_speed + pace.steps * robot.dt
    times, spare = [], []
    t = arrival = 0.0
    for dwell, distance, turn, so_far in legs:
        if dwell is not None:
            t = _time(t + dwell)
            times.append(t)
            continue
        need = _steps(turn / robot.w_max, robot) + _steps(distance / robot.v_max, robot)
        turned_waiting = min(turn, (t - arrival) * robot.w_max)
        arrival = t + _steps((turn - turned_waiting) / robot.w_max, robot) + _steps(distance / robot.v_max, robot)
        if pace.accumulates:
            end = _time(t + need * (1 + pace.factor) + pace.steps * robot.dt)
        else:
            share = total * so_far / max(travelled, 1e-12) if pace.by_distance else 0.0
            steps = pace.first_steps if pace.first_steps is not None and not times else pace.steps
            end = _time(max(share, arrival + steps * robot.dt))
        spare.append(end - arrival)
        times.append(end)
        t = end
    return times, spare


def _box(x: float, y: float, half: float) -> str:
    return (f"(x > {_num(x - half)} and x < {_num(x + half)} and y > {_num(y - half)} and y < {_num(y + half)})")


def _geometry(region: CaseRegion) -> shapely.Geometry:
    if region.box is not None:
        x0, x1, y0, y1 = region.box
        return shapely.box(x0, y0, x1, y1)
    return shapely.Polygon(region.polygon)


def _time(t: float) -> float:
    """A time rounded up to the millisecond (rounding only ever adds slack)."""
    return math.ceil(round(t * 1000, 6)) / 1000


def _round(value: float) -> float:
    return round(value, 3) + 0.0  # + 0.0 turns -0.0 into 0.0


def _num(value: float) -> str:
    text = f"{_round(value):.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _length(points: Sequence[tuple[float, float]]) -> float:
    return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(points, points[1:]))


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _clamp(value: float, low: float, high: float) -> float:
    return max(low, min(high, value))
