"""Logical and temporal verification on our instruction sets, the few-shot data and hand-made bad paths."""

from __future__ import annotations

import pytest

from app.verification import logical_spec, logical_verification, temporal_verification
from app.cascade._prompts import few_shot_examples
from app.domain import TimedWaypoint, Waypoint
from app.scenarios import ScenarioError, load_instructions, load_scenario
from app.stl import Always, Eventually, Formula, Implies, Not, Until

SCENARIOS = ("household", "chip", "navigation")


def _rows():
    for name in SCENARIOS:
        try:
            rows = load_instructions(name)
        except ScenarioError as exc:  # a missing set must fail the run, not hide its rows
            yield pytest.param(name, exc, id=f"{name}-instruction-set")
            continue
        for row in rows:
            yield pytest.param(name, row, id=row.id)


def _row_or_fail(row):
    if isinstance(row, Exception):
        pytest.fail(str(row))
    return row


@pytest.fixture(scope="module")
def scenarios():
    return {name: load_scenario(name) for name in SCENARIOS}


def _waypoints(points):
    return [Waypoint(x=x, y=y) for x, y, *_ in points]


@pytest.mark.parametrize("name, row", list(_rows()))
def test_logical_verification_accepts_every_witness(scenarios, name, row):
    row = _row_or_fail(row)
    scenario = scenarios[name]
    spec = scenario.spec(row.stl)
    verdict = logical_verification(logical_spec(spec), scenario, scenario.robot.start, _waypoints(row.witness))
    assert verdict.passed, f"{row.id}: rho {verdict.rho}: {verdict.explanation}"


@pytest.mark.parametrize("name, row", list(_rows()))
def test_temporal_verification_accepts_every_witness(scenarios, name, row):
    row = _row_or_fail(row)
    scenario = scenarios[name]
    verdict = temporal_verification(scenario.spec(row.stl), scenario, scenario.robot.start, row.timed_waypoints())
    assert verdict.passed, f"{row.id}: rho {verdict.rho}: {verdict.explanation}"


# (scenario, stl, path after the start, the clause the explanation must name)
BAD_PATHS = [
    pytest.param("household", "eventually[0,20](in(Kitchen)) and always(not in(Bedroom))",
                 [(7.0, 1.0), (0.5, 1.0)], "Bedroom", id="household-forbidden-room"),
    pytest.param("household", "eventually[0,10](in(LivingRoom)) and eventually[0,30](in(RestRoom2))",
                 [(3.5, 4.5), (5.0, 5.0)], "RestRoom2", id="household-skipped-room"),
    pytest.param("household", "(not in(Kitchen)) until[0,30] in(LivingRoom)",
                 [(0.5, 1.0), (3.5, 4.5)], "Kitchen", id="household-wrong-order"),
    pytest.param("household", "eventually[0,30](always[0,3](in(ExerciseRoom))) and eventually[0,60](in(Kitchen))",
                 [(0.5, 1.0)], "ExerciseRoom", id="household-skipped-dwell"),
    pytest.param("chip", "eventually[0,20](in(goal2))",
                 [(5.0, 3.5), (5.0, 5.5), (6.6, 5.5), (7.1, 4.1)], "door2", id="chip-door-before-key"),
    pytest.param("chip", "eventually[0,20](in(key3))",
                 [(3.0, 3.0), (1.0, 1.0)], "wall", id="chip-through-wall"),
    pytest.param("navigation", "eventually[0,30](in(G4))",
                 [(5.5, 5.2)], "C", id="navigation-goal-before-charging"),
    pytest.param("navigation", "eventually[0,30](in(G1))",
                 [(0.8, 4.8), (0.8, 4.8), (3.5, 9.0)], "O4", id="navigation-through-obstacle"),
]


@pytest.mark.parametrize("name, stl, points, clause", BAD_PATHS)
def test_logical_verification_still_rejects_bad_paths(scenarios, name, stl, points, clause):
    scenario = scenarios[name]
    waypoints = [Waypoint(x=x, y=y) for x, y in points]
    verdict = logical_verification(logical_spec(scenario.spec(stl)), scenario, scenario.robot.start, waypoints)
    assert not verdict.passed and verdict.rho < 0
    assert clause in verdict.explanation


def test_untimed_mode_rejects_correct_paths_the_relaxation_accepts(scenarios):
    """The authors' bound dropping turns 'charge for 3 s' into 'stay charging forever'."""
    scenario = scenarios["navigation"]
    example = few_shot_examples("navigation")[0]
    spec = scenario.spec(example["stl"])
    waypoints = [Waypoint(x=x, y=y) for x, y in example["waypoints"]]
    relaxed = logical_verification(logical_spec(spec, "relaxed"), scenario, scenario.robot.start, waypoints)
    authors = logical_verification(logical_spec(spec, "untimed"), scenario, scenario.robot.start, waypoints)
    assert relaxed.passed and not authors.passed


@pytest.mark.parametrize("name", SCENARIOS)
def test_few_shot_examples_pass_both_verifications(scenarios, name):
    scenario = scenarios[name]
    examples = few_shot_examples(name)
    assert examples, f"prompts/fewshot/{name}.json has no examples"
    for example in examples:
        spec = scenario.spec(example["stl"])
        waypoints = [Waypoint(x=x, y=y) for x, y in example["waypoints"]]
        logical = logical_verification(logical_spec(spec), scenario, scenario.robot.start, waypoints)
        assert logical.passed, f"{example['instruction']}: {logical.explanation}"
        timed = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(waypoints, example["times"], strict=True)]
        temporal = temporal_verification(spec, scenario, scenario.robot.start, timed)
        assert temporal.passed, f"{example['instruction']}: {temporal.explanation}"


def test_temporal_verification_names_the_segment_that_is_too_fast(scenarios):
    scenario = scenarios["household"]
    timed = [TimedWaypoint(x=3.5, y=4.5, t=3.0), TimedWaypoint(x=0.5, y=1.0, t=3.5)]
    verdict = temporal_verification(
        scenario.spec("eventually[0,10](in(Kitchen))"), scenario, scenario.robot.start, timed
    )
    assert not verdict.passed
    assert verdict.rho == pytest.approx(3.0 - 4.61 / 0.5, abs=0.01)
    assert "segment 2 from (3.5, 4.5) at t=3 s to (0.5, 1) at t=3.5 s covers 4.61 m in 0.5 s (9.22 m/s)" in (
        verdict.explanation
    )
    assert "it needs at least 1.54 s" in verdict.explanation


def test_temporal_verification_refuses_decreasing_times(scenarios):
    scenario = scenarios["household"]
    timed = [TimedWaypoint(x=3.5, y=4.5, t=3.0), TimedWaypoint(x=0.5, y=1.0, t=2.0)]
    verdict = temporal_verification(scenario.spec("eventually[0,10](in(Kitchen))"), scenario, scenario.robot.start, timed)
    assert not verdict.passed
    assert "Impossible times: waypoint 2 has t=2 s, earlier than the previous one (t=3 s)" in verdict.explanation


def _kinds(formula: Formula) -> set[str]:
    """The kinds of clause a few-shot formula shows: sequence (an eventually inside an eventually), dwell
    (a bounded always), until, implies and avoidance (an always of a negation)."""
    kinds, stack = set(), [(formula, False)]
    while stack:
        node, under_eventually = stack.pop()
        if isinstance(node, Eventually) and under_eventually:
            kinds.add("sequence")
        if isinstance(node, Always) and node.interval is not None and node.interval.bounded:
            kinds.add("dwell")
        if isinstance(node, Always) and isinstance(node.child, Not):
            kinds.add("avoidance")
        if isinstance(node, Until):
            kinds.add("until")
        if isinstance(node, Implies):
            kinds.add("implies")
        stack.extend((child, under_eventually or isinstance(node, Eventually)) for child in node.children)
    return kinds


@pytest.mark.parametrize("name", SCENARIOS)
def test_few_shot_examples_cover_the_operators_in_both_styles_with_their_reasoning(scenarios, name):
    examples = few_shot_examples(name)
    assert len(examples) >= 5
    formulas = [example["stl"] for example in examples]
    shown = set().union(*(_kinds(scenarios[name].parse(stl)) for stl in formulas))
    assert shown >= {"sequence", "dwell", "until", "implies", "avoidance"}, shown
    # a dwell formula held by two equal waypoints in a row
    held = [
        example for example in examples if any(a == b for a, b in zip(example["waypoints"], example["waypoints"][1:]))
    ]
    assert any("dwell" in _kinds(scenarios[name].parse(example["stl"])) for example in held)
    assert any("in(" in stl for stl in formulas) and any(" x > " in f" {stl}" or "(x > " in stl for stl in formulas)
    for example in examples:
        assert set(example["reasoning"]) == {"translation", "task", "time"}, example["instruction"]
