"""Proofs of unsatisfiability: every impossible spec of the table is proved, no spec with a witness ever is."""

import json
import math
import random
from pathlib import Path

import pytest

from app.domain import TimedWaypoint
from app.scenarios import load_instructions, load_scenario
from app.solver import solve
from app.solver._analysis import analyse
from app.solver._ir import to_ir
from app.solver._proofs import unsatisfiable_reason
from app.solver._solve import region_names, scenario_bounds
from app.stl import Signal, robustness
from app.verification import temporal_verification

DATA = Path(__file__).resolve().parents[2] / "bench" / "data"
IMPOSSIBLE = [json.loads(line) for line in (DATA / "impossible_specs.jsonl").read_text().splitlines()]
SCENARIOS = ("household", "chip", "navigation")


@pytest.fixture(scope="module")
def scenarios():
    return {name: load_scenario(name) for name in SCENARIOS}


def proof(scenario, stl: str, start: tuple[float, float] | None = None) -> str | None:
    """The solver's proof of unsatisfiability for `stl` (with the standing rules), or None."""
    start = start or (scenario.robot.start.x, scenario.robot.start.y)
    info = analyse(to_ir(scenario.spec(stl)), scenario_bounds(scenario), start, region_names(scenario))
    return unsatisfiable_reason(info, float(scenario.robot.v_max))


@pytest.mark.parametrize("row", IMPOSSIBLE, ids=[f"{r['scenario']}: {r['stl'][:50]}" for r in IMPOSSIBLE])
def test_every_impossible_spec_of_the_table_is_proved_unsatisfiable(scenarios, row):
    scenario = scenarios[row["scenario"]]
    result = solve(scenario.spec(row["stl"]), scenario, effort=200)
    assert result.status == "unsatisfiable", result.reason
    assert result.reason and result.timed_waypoints == []


def test_the_table_covers_every_proof_class():
    assert len(IMPOSSIBLE) >= 15
    stls = " ".join(r["stl"] for r in IMPOSSIBLE)
    shapes = ("always[1.5, 5]", "eventually[0, 1]", "always (not in(Kitchen))", "until", "implies", "always eventually")
    for shape in shapes:
        assert shape in stls, shape


@pytest.mark.parametrize(
    "stl",
    [
        "eventually[3700, 3705] in(Kitchen)",
        "eventually[99990, 100000] in(Kitchen)",
        "eventually[1e300, 1e301] in(Kitchen)",
        "always[5000, 5001] in(Kitchen)",
    ],
)
def test_windows_past_the_longest_plan_make_the_solver_give_up_without_claiming_a_proof(scenarios, stl):
    household = scenarios["household"]
    assert proof(household, stl) is None
    result = solve(household.spec(stl), household, effort=200)
    assert result.status == "gave_up" and result.timed_waypoints == []
    assert "the spec's windows lie past the longest plan the solver makes (3600 s)" in result.reason
    assert "in Kitchen no earlier than t = " in result.reason


def test_a_window_past_the_longest_plan_is_met_by_the_robot_held_in_the_room(scenarios):
    """Why it is no proof: drive into the Kitchen and stay; the verdict judges the robot held there."""
    household = scenarios["household"]
    spec = household.spec("eventually[3700, 3705] in(Kitchen)")
    assert temporal_verification(spec, household, household.robot.start, [TimedWaypoint(x=0.5, y=1.0, t=2.0)]).passed


def test_a_trap_whose_later_window_can_be_met_inside_it_is_not_claimed_impossible(scenarios):
    """Once in the LivingRoom the robot never leaves, and each moment there needs x > 3 2-7 s later: a
    robot that ends at (4, 4.5) and is held there meets it, so the trap is no proof."""
    household = scenarios["household"]
    stl = (
        "eventually in(LivingRoom) and always (in(LivingRoom) implies (always[0, 2] in(LivingRoom) "
        "and eventually[2, 7] (x > 3)))"
    )
    assert proof(household, stl) is None
    witness = [TimedWaypoint(x=4.0, y=4.5, t=3.0)]
    assert temporal_verification(household.spec(stl), household, household.robot.start, witness).passed


def _witness_rows():
    for name in SCENARIOS:
        for row in load_instructions(name):
            yield name, row.id, row.stl, [(t, x, y) for x, y, t in row.witness]
        for path in sorted(DATA.glob(f"solver_*_{name}.jsonl")):  # tuning, held-out, chip's key chains
            for line in path.read_text().splitlines():
                row = json.loads(line)
                yield name, row["id"], row["stl"], [(t, x, y) for x, y, t in row["witness"]]


def test_no_spec_with_a_stored_witness_is_proved_unsatisfiable(scenarios):
    claimed = []
    count = 0
    for name, row_id, stl, witness in _witness_rows():
        count += 1
        reason = proof(scenarios[name], stl)
        if reason is not None:
            claimed.append(f"{row_id}: {reason}")
    assert count >= 500
    assert not claimed


def _random_formula(rng: random.Random, regions: list[str], depth: int = 0) -> str:
    atom = f"in({rng.choice(regions)})"
    if depth >= 2 or rng.random() < 0.25:
        return atom if rng.random() < 0.8 else f"not {atom}"
    a, b = sorted(rng.uniform(0, 12) for _ in range(2))
    window = rng.choice(["", f"[0, {b:.1f}]", f"[{a:.1f}, {b:.1f}]"])
    inner = _random_formula(rng, regions, depth + 1)
    other = _random_formula(rng, regions, depth + 1)
    return rng.choice([
        f"eventually{window} ({inner})",
        f"always{window} ({inner})",
        f"({inner}) and ({other})",
        f"({inner}) or ({other})",
        f"({inner}) until{window} ({other})",
        f"always (({atom}) implies eventually{window} ({inner}))",
        f"always not {atom}",
    ])


def _random_path(rng: random.Random, scenario) -> list[tuple[float, float, float]]:
    """A timed path from the start through random region points, no faster than v_max."""
    start = scenario.robot.start
    boxes = [r.box for r in scenario.regions if r.box is not None and r.kind not in ("wall", "obstacle", "door")]
    path = [(0.0, start.x, start.y)]
    for _ in range(rng.randint(1, 4)):
        box = rng.choice(boxes)
        x, y = rng.uniform(box.x_min, box.x_max), rng.uniform(box.y_min, box.y_max)
        t, px, py = path[-1]
        speed = rng.uniform(0.5, 1.0) * scenario.robot.v_max
        path.append((t + math.hypot(x - px, y - py) / speed + rng.choice([0.0, 0.0, 2.0]), x, y))
        if rng.random() < 0.5:
            path.append((path[-1][0] + rng.uniform(0.5, 4), x, y))
    path.append((path[-1][0] + 1.0, path[-1][1], path[-1][2]))
    return path


def test_random_specs_that_a_random_path_satisfies_are_never_proved_unsatisfiable(scenarios):
    """A fuzz over the grammar: whenever the path is a witness (rho >= 0), no proof may apply."""
    rng = random.Random(14)
    scenario = scenarios["household"]
    regions = [r.name for r in scenario.regions]
    witnessed = 0
    wrongly_proved = []
    for _ in range(600):
        stl = _random_formula(rng, regions)
        path = _random_path(rng, scenario)
        spec = scenario.spec(stl)
        rho = float(robustness(spec, Signal.from_timed_waypoints(path, period=scenario.robot.dt, max_step=0.05)))
        if rho >= 0:
            witnessed += 1
            reason = proof(scenario, stl)
            if reason is not None:
                wrongly_proved.append(f"{stl}: {reason}")
    assert witnessed >= 100
    assert not wrongly_proved


@pytest.mark.parametrize(
    "stl",
    [
        "always eventually in(Kitchen) and always eventually in(ExerciseRoom)",
        "always(eventually[0,20](in(Kitchen)) and eventually[0,20](in(ExerciseRoom)))",
        "eventually[0,5] (always in(Kitchen)) and always eventually[2,4] in(ExerciseRoom)",
        "always[3,] eventually in(Kitchen) and always eventually in(ExerciseRoom)",
    ],
)
def test_a_patrol_between_disjoint_rooms_is_proved_in_words_about_the_final_pose(household, stl):
    result = solve(household.spec(stl), household, effort=150_000)
    assert result.status == "unsatisfiable", result.reason
    assert "held at its last pose" in result.reason
    assert "Kitchen" in result.reason and "ExerciseRoom" in result.reason and "cannot end in both" in result.reason
    assert result.stats["time_s"] < 5  # a proof, not a search: no effort is spent


@pytest.mark.parametrize(
    "stl",
    [
        "always eventually in(Kitchen)",  # end in the Kitchen
        "always eventually in(Kitchen) and eventually in(ExerciseRoom)",  # visit, then end in the Kitchen
        "always (eventually[0,20] in(Kitchen) or eventually[0,20] in(ExerciseRoom))",
        "always[0,30] eventually[0,20] in(Kitchen) and always[0,30] eventually[0,20] in(ExerciseRoom)",
    ],
)
def test_recurrence_that_one_final_pose_can_meet_is_not_proved(household, stl):
    assert proof(household, stl) is None

