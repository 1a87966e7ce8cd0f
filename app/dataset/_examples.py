"""Task and time examples for one solved spec: the cascade's own first prompts, answers written from what
the solver and the geometry say, each passed through the stage's parser and verifier before it counts.

The reasoning states only computed facts: which region (and clause) each waypoint lies in, what the
straight line past a via point would cross, the order the clauses force, each leg's shortest time at
v_max and w_max against the time given, and each windowed clause against the time of the waypoint
that serves it. It claims no check beyond those.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import shapely

from app.cascade._llm_planners import TimesAnswer, WaypointsAnswer, off_the_map, times_out_of_range
from app.cascade._prompts import task_messages, time_messages
from app.cascade._timing import legs
from app.contracts import PlanContext
from app.contracts.attempts import AttemptRecorder
from app.domain import Attempt, Budgets, Pose, Stage, TimedWaypoint, Waypoint
from app.dataset._specgen import Clause, SpecDraft
from app.scenarios import SOLID_KINDS, Scenario
from app.verification import logical_spec, logical_verification, temporal_verification

COORD_DIGITS = 3
TIME_DIGITS = 2
_SAME_PLACE_M = 1e-6
_WAIT_S = 0.3  # a leg this much over its shortest time is said to be so


class _NoSink:
    """The prompts are rendered, never sent: no attempt is made."""

    async def record(self, attempt: Attempt) -> None:
        return None

    async def stage_started(self, stage: Stage) -> None:
        return None

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        return None


def plan_context(scenario: Scenario, stl: str) -> PlanContext:
    """The context the cascade gives its task and time planners for an STL request on `scenario`."""
    spec = scenario.spec(stl)
    return PlanContext(
        scenario=scenario, instruction=None, stl=stl, spec=spec, start=scenario.robot.start, budgets=Budgets(),
        sink=AttemptRecorder(_NoSink()), logical_spec=logical_spec(spec),
    )


@dataclass
class Example:
    stage: str  # "task" | "time"
    messages: list[dict[str, str]]  # system and user, as the cascade renders them
    answer: str  # the assistant's reply: JSON, reasoning first
    parsed: Any  # the waypoints [[x, y], ...] or the times [t, ...]
    rho: float
    check: str
    mistake: str | None = None  # a retry example's mistake class


@dataclass
class Rejected:
    stage: str
    why: str


def build_examples(
    scenario: Scenario, draft: SpecDraft, timed: Sequence[TimedWaypoint]
) -> tuple[list[Example], list[Rejected]]:
    """The task example and, when it passes, the time example for the solver's `timed` waypoints."""
    context = plan_context(scenario, draft.stl)
    start = context.start
    points = [(round(p.x, COORD_DIGITS), round(p.y, COORD_DIGITS)) for p in timed]
    waypoints = [Waypoint(x=x, y=y) for x, y in points]
    regions = _regions_at(scenario, points)
    task_answer = json.dumps(
        {"reasoning": task_reasoning(scenario, draft, start, points, regions), "waypoints": [list(p) for p in points]},
        ensure_ascii=False,
    )
    parsed_task = WaypointsAnswer.model_validate_json(task_answer)  # the stage's own parse
    problem = off_the_map(scenario, parsed_task.waypoints)
    if problem is not None:
        return [], [Rejected("task", f"parse: {problem}")]
    assert context.logical_spec is not None
    verdict = logical_verification(context.logical_spec, scenario, start, waypoints)
    if not verdict.passed:
        return [], [Rejected("task", f"logical verification: {_first_line(verdict.explanation)}")]
    task = Example("task", task_messages(context, []), task_answer, [list(p) for p in points], verdict.rho, verdict.check)

    times = _times(start, timed, waypoints, float(scenario.robot.v_max))
    time_answer = json.dumps(
        {"reasoning": time_reasoning(scenario, draft, start, waypoints, times, regions), "times": times},
        ensure_ascii=False,
    )
    parsed_times = TimesAnswer.model_validate_json(time_answer)
    problem = times_out_of_range(parsed_times.times)
    if problem is None and len(parsed_times.times) != len(waypoints):
        problem = f"{len(parsed_times.times)} times for {len(waypoints)} waypoints"
    if problem is not None:
        return [task], [Rejected("time", f"parse: {problem}")]
    assert context.spec is not None
    timed_answer = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(waypoints, parsed_times.times)]
    verdict = temporal_verification(context.spec, scenario, start, timed_answer)
    if not verdict.passed:
        return [task], [Rejected("time", f"temporal verification: {_first_line(verdict.explanation)}")]
    time = Example("time", time_messages(context, waypoints, []), time_answer, times, verdict.rho, verdict.check)
    return [task, time], []


def _first_line(text: str) -> str:
    return (text or "").strip().splitlines()[0] if (text or "").strip() else "refused"


def _times(start: Pose, timed: Sequence[TimedWaypoint], waypoints: Sequence[Waypoint], v_max: float) -> list[float]:
    """The solver's times to TIME_DIGITS, rounded up, and never a leg of the rounded waypoints shorter than
    its drive at v_max (rounding a time or a coordinate could otherwise make a leg too fast)."""
    scale = 10**TIME_DIGITS
    up = lambda t: math.ceil(t * scale - 1e-6) / scale
    times, previous, here = [], 0.0, (start.x, start.y)
    for point, waypoint in zip(timed, waypoints):
        drive = math.dist(here, (waypoint.x, waypoint.y)) / v_max
        t = max(up(point.t), up(previous + drive * (1 + 1e-9)) if drive > 0 else previous)
        times.append(t)
        previous, here = t, (waypoint.x, waypoint.y)
    return times


def _regions_at(scenario: Scenario, points: Sequence[tuple[float, float]]) -> list[list[str]]:
    """Per point the names of the regions it lies strictly inside."""
    return [
        [region.name for region in scenario.regions if region.geometry.contains(shapely.Point(x, y))]
        for x, y in points
    ]


def inside_intervals(geometry: shapely.Polygon, path: Sequence[tuple[float, float, float]]) -> list[tuple[float, float]]:
    """The time intervals the piecewise-linear timed `path` [(x, y, t), ...] spends inside `geometry`."""
    intervals: list[tuple[float, float]] = []
    for (x0, y0, t0), (x1, y1, t1) in zip(path, path[1:]):
        length = math.hypot(x1 - x0, y1 - y0)
        if length < _SAME_PLACE_M:
            pieces = [(0.0, 1.0)] if geometry.contains(shapely.Point(x0, y0)) else []
        else:
            cut = geometry.intersection(shapely.LineString([(x0, y0), (x1, y1)]))
            parts = getattr(cut, "geoms", [cut])
            pieces = []
            for part in parts:
                if part.is_empty or part.geom_type != "LineString" or part.length < 1e-9:
                    continue
                ends = [math.hypot(px - x0, py - y0) / length for px, py in part.coords]
                pieces.append((min(ends), max(ends)))
        for a, b in sorted(pieces):
            span = (t0 + a * (t1 - t0), t0 + b * (t1 - t0))
            if intervals and span[0] <= intervals[-1][1] + 1e-9:
                intervals[-1] = (intervals[-1][0], max(intervals[-1][1], span[1]))
            else:
                intervals.append(span)
    return intervals


def _fmt(value: float) -> str:
    return f"{value:.2f}".rstrip("0").rstrip(".")


def _point_text(point: tuple[float, float]) -> str:
    return f"({_fmt(point[0])}, {_fmt(point[1])})"


def _clauses_naming(draft: SpecDraft, name: str) -> list[int]:
    return [number for number, clause in enumerate(draft.clauses, start=1) if name in clause.regions and not clause.avoid]


def _why_there(scenario: Scenario, draft: SpecDraft, name: str) -> str:
    clauses = _clauses_naming(draft, name)
    if clauses:
        return f"{name} (clause {', '.join(map(str, clauses))})"
    rules = [rule.name for rule in scenario.rules if f"in({name})" in rule.stl.replace(" ", "")]
    return f"{name} (named by the standing rule {', '.join(rules)})" if rules else name


def _crossed(scenario: Scenario, a: tuple[float, float], b: tuple[float, float], names: Sequence[str]) -> list[str]:
    if math.dist(a, b) < _SAME_PLACE_M:
        return []
    line = shapely.LineString([a, b])
    return [name for name in names if scenario.region(name).geometry.intersection(line).length > 1e-9]


def _avoided(scenario: Scenario, draft: SpecDraft) -> list[str]:
    names = [name for clause in draft.clauses if clause.avoid for name in clause.regions]
    names += [region.name for region in scenario.regions if region.kind in SOLID_KINDS]
    return list(dict.fromkeys(names))


def task_reasoning(
    scenario: Scenario, draft: SpecDraft, start: Pose, points: Sequence[tuple[float, float]], regions: list[list[str]]
) -> str:
    lines = ["The specification asks for:"]
    lines += [f"{number}. {clause.text}: {clause.meaning}." for number, clause in enumerate(draft.clauses, start=1)]
    if scenario.rules:
        lines.append("The standing rules hold as well: " + "; ".join(f"{rule.name} ({rule.description})" for rule in scenario.rules) + ".")
    if draft.order:
        lines.append(f"Order: {' -> '.join(draft.order)}, because {draft.order_reason}.")
    windows = sorted(
        ((clause.window[1], clause.regions[0]) for clause in draft.clauses if clause.window and not clause.avoid
         and clause.window[0] == 0 and len(clause.regions) == 1),
    )
    if len(windows) > 1:
        lines.append("Deadlines: " + ", ".join(f"{name} by {t:g} s" for t, name in windows) + ", so the earlier deadline is served first.")

    avoided = _avoided(scenario, draft)
    path = [(float(start.x), float(start.y)), *points]
    lines.append(f"From the start {_point_text(path[0])}:")
    for number, point in enumerate(points, start=1):
        previous = path[number - 1]
        inside = regions[number - 1]
        if math.dist(previous, point) < _SAME_PLACE_M:
            where = f" in {inside[0]}" if inside else ""
            lines.append(f"- waypoint {number} {_point_text(point)} repeats the one before: the robot stays{where}.")
            continue
        if inside:
            served = [_why_there(scenario, draft, name) for name in inside]
            lines.append(f"- waypoint {number} {_point_text(point)} lies inside {', '.join(served)}.")
            continue
        following = path[number + 1] if number + 1 < len(path) else None
        blocked = _crossed(scenario, previous, following, avoided) if following is not None else []
        if blocked and following is not None:
            lines.append(
                f"- waypoint {number} {_point_text(point)} is a via point in no region: the straight line from "
                f"{_point_text(previous)} to {_point_text(following)} would cross {', '.join(blocked)}."
            )
        else:
            lines.append(f"- waypoint {number} {_point_text(point)} is a via point in no region.")

    checks = []
    visited = [(number, name) for number, inside in enumerate(regions, start=1) for name in inside]
    for clause in draft.clauses:
        if clause.avoid:
            hits = [n for n, (a, b) in enumerate(zip(path, path[1:]), start=1) if _crossed(scenario, a, b, clause.regions)]
            if not hits:
                checks.append(f"no leg enters {clause.regions[0]}")
            else:
                until = f" only until t = {clause.window[1]:g} s (the time planner's to meet)" if clause.window else ""
                checks.append(f"legs {', '.join(map(str, hits))} enter {clause.regions[0]}, which the clause forbids{until}")
    hard = [region.name for region in scenario.regions if region.kind in SOLID_KINDS]
    if hard:
        touching = [n for n, (a, b) in enumerate(zip(path, path[1:]), start=1) if _crossed(scenario, a, b, hard)]
        checks.append("no leg crosses a wall or obstacle" if not touching else
                      f"legs {', '.join(map(str, touching))} touch a wall or obstacle")
    for door in (region.name for region in scenario.regions if region.kind == "door"):
        legs_through = [n for n, (a, b) in enumerate(zip(path, path[1:]), start=1) if _crossed(scenario, a, b, [door])]
        if legs_through:
            keys = list(dict.fromkeys(f"{name} at waypoint {n}" for n, name in visited if n < legs_through[0]
                                      and scenario.region(name).kind == "key" and name not in
                                      {m for k, m in visited if k < n}))
            before = f", after {', '.join(keys)}" if keys else ""
            checks.append(f"{door} is first crossed on leg {legs_through[0]}{before}")
    if visited:
        first_visits = list(dict.fromkeys(name for _, name in visited))
        checks.append("regions entered at waypoints, in order: " + ", ".join(first_visits))
    if checks:
        lines.append("Along the path: " + "; ".join(checks) + ".")
    return "\n".join(lines)


def time_reasoning(
    scenario: Scenario, draft: SpecDraft, start: Pose, waypoints: Sequence[Waypoint], times: Sequence[float],
    regions: list[list[str]],
) -> str:
    robot = scenario.robot
    v_max, w_max = float(robot.v_max), float(robot.w_max)
    lines = [f"Each leg needs at least its turn at w_max = {w_max:g} rad/s plus its drive at v_max = {v_max:g} m/s."]
    previous = 0.0
    for leg, t in zip(legs(start, waypoints, v_max, w_max), times):
        given = t - previous
        if leg.distance < _SAME_PLACE_M:
            lines.append(f"- waypoint {leg.number}: same place as before, held {_fmt(given)} s, t = {_fmt(t)} s.")
        else:
            extra = given - leg.shortest_s
            note = f", {_fmt(extra)} s more than its shortest" if extra > _WAIT_S else ""
            lines.append(
                f"- waypoint {leg.number}: {_fmt(leg.distance)} m and a {_fmt(leg.turn)} rad turn need at least "
                f"{_fmt(leg.shortest_s)} s; it gets {_fmt(given)} s{note}, t = {_fmt(t)} s."
            )
        previous = t
    timed_checks = []
    path = [(float(start.x), float(start.y), 0.0), *((p.x, p.y, t) for p, t in zip(waypoints, times))]
    for number, clause in enumerate(draft.clauses, start=1):
        if (clause.window is None and not clause.dwell_s) or len(clause.regions) != 1:
            continue
        name = clause.regions[0]
        spans = inside_intervals(scenario.region(name).geometry, path)
        if clause.avoid:
            assert clause.window is not None
            first = f"the path first enters it at t = {_fmt(spans[0][0])} s" if spans else "the path never enters it"
            timed_checks.append(f"clause {number} keeps the robot out of {name} until t = {clause.window[1]:g} s: {first}")
            continue
        if not spans:
            continue
        if clause.dwell_s:
            span = next((span for span in spans if span[1] - span[0] >= clause.dwell_s), spans[0])
            timed_checks.append(
                f"clause {number} needs {clause.dwell_s:g} s in {name}: the path is inside it from t = {_fmt(span[0])} "
                f"to {_fmt(span[1])} s"
            )
        elif clause.window is not None:
            lo, hi = clause.window
            span = next((span for span in spans if span[1] >= lo and span[0] <= hi), spans[0])
            timed_checks.append(
                f"clause {number} wants {name} within [{lo:g}, {hi:g}] s: the path is inside it from t = "
                f"{_fmt(span[0])} to {_fmt(span[1])} s"
            )
    if timed_checks:
        lines.append("Against the windows: " + "; ".join(timed_checks) + ".")
    return "\n".join(lines)


def _wrong_task(scenario: Scenario, draft: SpecDraft, points: Sequence[tuple[float, float]],
                regions: list[list[str]]) -> tuple[str, list[tuple[float, float]], str] | None:
    """(mistake class, wrong waypoints, the wrong answer's own account of them), or None when none fits."""
    order = list(dict.fromkeys(draft.order))
    if len(order) >= 2:
        wrong = [scenario.region(name).centre for name in reversed(order)]
        return "wrong order", wrong, "Visit " + ", then ".join(reversed(order)) + "."
    wanted = [name for clause in draft.clauses if not clause.avoid for name in clause.regions]
    if not wanted:
        return None
    missed = wanted[-1]
    kept = [point for point, inside in zip(points, regions) if missed not in inside]
    if not kept or len(kept) == len(points):
        return None
    visits = [name for inside in regions for name in inside if name != missed]
    account = ("Visit " + ", then ".join(dict.fromkeys(visits)) + ".") if visits else "Go by the via points."
    return "missed visit", kept, account


def _wrong_times(scenario: Scenario, draft: SpecDraft, start: Pose, waypoints: Sequence[Waypoint],
                 times: Sequence[float]) -> tuple[str, list[float], str] | None:
    robot = scenario.robot
    shortest = [leg.shortest_s for leg in legs(start, waypoints, float(robot.v_max), float(robot.w_max))]
    if any(clause.dwell_s for clause in draft.clauses):
        wrong, previous_t, shift = [], 0.0, 0.0
        for i, t in enumerate(times):
            hold = t - previous_t
            same = i > 0 and math.dist((waypoints[i].x, waypoints[i].y), (waypoints[i - 1].x, waypoints[i - 1].y)) < _SAME_PLACE_M
            if same and hold > 0.2:
                shift += hold - 0.1
            wrong.append(round(t - shift, TIME_DIGITS))
            previous_t = t
        return "missed dwell", wrong, "Each waypoint at the times the legs need; a repeated waypoint 0.1 s after the one before."
    if any(clause.window and clause.window[0] > 0 or clause.avoid and clause.window for clause in draft.clauses):
        wrong, t = [], 0.0
        for seconds in shortest:
            t += max(seconds * 1.1, seconds + 0.3) if seconds > 0 else 0.1
            wrong.append(round(t, TIME_DIGITS))
        return "too-early arrival", wrong, "Each leg at its shortest time plus the margin, as early as possible."
    return None


def retry_examples(
    scenario: Scenario, draft: SpecDraft, task: Example, time: Example | None,
) -> tuple[list[Example], list[Rejected]]:
    """A wrong first answer of a known mistake class, the verifier's real feedback on it (rendered as the
    cascade renders a retry), and the verified answer as the second reply; a wrong answer the verifier
    would not refuse is counted and left out."""
    from app.contracts import Feedback

    context = plan_context(scenario, draft.stl)
    start = context.start
    points = [tuple(p) for p in task.parsed]
    regions = _regions_at(scenario, points)
    made: list[Example] = []
    rejected: list[Rejected] = []
    wrong_task = _wrong_task(scenario, draft, points, regions)
    if wrong_task is not None:
        mistake, wrong, account = wrong_task
        wrong = [(round(x, COORD_DIGITS), round(y, COORD_DIGITS)) for x, y in wrong]
        assert context.logical_spec is not None
        verdict = logical_verification(context.logical_spec, scenario, start, [Waypoint(x=x, y=y) for x, y in wrong])
        if verdict.passed:
            rejected.append(Rejected("task-retry", f"the {mistake} answer passes logical verification"))
        else:
            reply = json.dumps({"reasoning": account, "waypoints": [list(p) for p in wrong]}, ensure_ascii=False)
            messages = task_messages(context, [Feedback("task", [list(p) for p in wrong], verdict.explanation, verdict.rho, reply=reply)])
            made.append(_corrected("task-retry", messages, task, verdict.explanation, mistake))
    if time is not None:
        waypoints = [Waypoint(x=x, y=y) for x, y in points]
        wrong_times = _wrong_times(scenario, draft, start, waypoints, time.parsed)
        if wrong_times is not None:
            mistake, wrong_t, account = wrong_times
            assert context.spec is not None
            timed = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(waypoints, wrong_t)]
            verdict = temporal_verification(context.spec, scenario, start, timed)
            if verdict.passed:
                rejected.append(Rejected("time-retry", f"the {mistake} answer passes temporal verification"))
            else:
                reply = json.dumps({"reasoning": account, "times": wrong_t}, ensure_ascii=False)
                feedback = Feedback("time", [[p.x, p.y, p.t] for p in timed], verdict.explanation, verdict.rho, reply=reply)
                messages = time_messages(context, waypoints, [feedback])
                made.append(_corrected("time-retry", messages, time, verdict.explanation, mistake))
    return made, rejected


def _corrected(stage: str, messages: list[dict[str, str]], right: Example, explanation: str, mistake: str) -> Example:
    answer = json.loads(right.answer)
    clauses = [line[2:] for line in (explanation or "").splitlines() if line.startswith("- ")]
    why = clauses[0] if clauses else _first_line(explanation)
    answer["reasoning"] = f"The first answer was refused ({mistake}): {why}\n{answer['reasoning']}"
    return Example(stage, messages, json.dumps(answer, ensure_ascii=False), right.parsed, right.rho, right.check, mistake)
