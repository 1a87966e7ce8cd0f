"""Example formulas made from a scenario's own regions plan as written on the LLM-free solver (built-in
maps and maps the project was not built for), and reach users through `t3 scenarios NAME` (`GET /scenarios/{name}`:
tests/api/test_scenario_examples.py)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from app.scenarios import example_formulas, load_scenario, load_scenario_file
from app.solver import solve, stage_acceptance
from tests.utils.paths import REPO_ROOT

MAPS = Path(__file__).resolve().parents[1] / "solver" / "maps"
BUILTIN = ("household", "chip", "navigation")


def _scenarios():
    return [load_scenario(name) for name in BUILTIN] + [load_scenario_file(MAPS / "office.yaml")]


@pytest.mark.parametrize("scenario", _scenarios(), ids=lambda s: s.name)
def test_every_example_formula_plans_as_written(scenario):
    examples = example_formulas(scenario)
    assert len(examples) == 5 and len({e.stl for e in examples}) == 5
    assert "<" not in " ".join(e.stl for e in examples)
    for example in examples:
        spec = scenario.spec(example.stl)  # parses over the scenario's regions, standing rules added
        start = scenario.robot.start
        result = solve(spec, scenario, effort=20_000, accept=stage_acceptance(spec, scenario, start))
        assert result.status == "solved", f"{example.stl}: {result.reason}"
        assert result.tracked_rho is not None and result.tracked_rho >= 0


def _first_region(scenario) -> str:
    return re.search(r"in\((\w+)\)", example_formulas(scenario)[0].stl)[1]


def test_the_first_example_goes_to_the_nearest_region_the_robot_may_enter_and_is_not_in():
    chip = load_scenario("chip")
    region = chip.region(_first_region(chip))
    assert region.kind not in ("wall", "obstacle", "door")
    household = load_scenario("household")
    assert _first_region(household) == "LivingRoom"  # the start (1, 3) lies in none; LivingRoom is the nearest


def test_t3_scenarios_name_prints_the_examples():
    result = subprocess.run([sys.executable, "-m", "app", "scenarios", "navigation"], capture_output=True, text=True,
                            timeout=60, cwd=REPO_ROOT, env={**os.environ, "COLUMNS": "250"})
    assert result.returncode == 0, result.stderr
    assert "docs/formulas.md" in result.stdout
    for example in example_formulas(load_scenario("navigation")):
        assert example.stl in result.stdout



def test_the_guide_lists_the_generated_examples_and_its_patrol_plans():
    guide = (REPO_ROOT / "docs" / "formulas.md").read_text()
    for name in BUILTIN:
        section = guide.split(f"### {name}\n", 1)[1].split("\n\n###", 1)[0]
        listed = [line.split("`")[1] for line in section.splitlines() if line.startswith("| `")]
        assert listed == [e.stl for e in example_formulas(load_scenario(name))], name
    household = load_scenario("household")
    patrol = next(line.strip() for line in guide.splitlines() if line.startswith("      eventually[0,20](in(LivingRoom)"))
    spec = household.spec(patrol)
    result = solve(spec, household, effort=20_000, accept=stage_acceptance(spec, household, household.robot.start))
    assert result.status == "solved", result.reason
    visits = result.stats["visits"]
    assert visits.count("Kitchen") >= 2 and visits.count("LivingRoom") >= 2
