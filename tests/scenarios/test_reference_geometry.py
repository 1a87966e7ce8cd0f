"""The scenario files hold exactly the geometry ../shared/scenarios.md fixes."""

import re

import pytest

from tests.utils.paths import SHARED_DIR
from app.scenarios import load_scenario

REFERENCE = SHARED_DIR / "scenarios.md"
NUMBER = r"-?\d+(?:\.\d+)?"
pytestmark = pytest.mark.shared_data


@pytest.fixture(scope="module")
def reference() -> dict[str, str]:
    if not REFERENCE.exists():
        pytest.skip(f"{REFERENCE} is absent: the reference geometry lives in ../shared, which a user's clone has not")
    sections = re.split(r"^## ", REFERENCE.read_text(), flags=re.M)[1:]
    return {section.split("\n", 1)[0].strip(): section for section in sections}


def _boxes(text: str) -> dict[str, tuple[float, ...]]:
    pattern = rf"\b(\w+) \(({NUMBER}), ({NUMBER}), ({NUMBER}), ({NUMBER})\)"
    return {m[0]: tuple(float(v) for v in m[1:]) for m in re.findall(pattern, text)}


def _box(scenario, name):
    return tuple(scenario.region(name).box.as_list())


def test_household_rooms_colours_and_robot_match_the_reference(reference):
    household = load_scenario("household")
    rows = re.findall(rf"^\| (\w+) \| (\w+) \| \(([^)]*)\) \|$", reference["household"], flags=re.M)
    assert len(rows) == 8
    for name, colour, box in rows:
        assert household.region(name).colour == colour
        assert _box(household, name) == tuple(float(v) for v in box.split(","))
    start = household.robot.start
    assert (household.bounds.as_list(), start.x, start.y, start.theta) == ([0, 10, 0, 10], 1, 3, 1.0)
    assert (household.robot.dt, household.robot.v_max, household.robot.w_max) == (0.1, 3, 5)


def test_navigation_regions_and_rules_match_the_reference(reference):
    navigation = load_scenario("navigation")
    boxes = _boxes(reference["navigation"])
    assert {n for n in boxes if re.fullmatch(r"[OCG]\d", n)} == {r.name for r in navigation.regions}
    for region in navigation.regions:
        assert _box(navigation, region.name) == boxes[region.name]
    rule = re.search(r"`(\(not \(in\(G1\).*)`", reference["navigation"])[1]
    assert navigation.rules[1].stl.replace(" ", "") == rule.replace(" ", "")


def test_chip_doors_keys_goals_and_walls_match_the_reference(reference):
    chip = load_scenario("chip")
    text = reference["chip"]
    boxes = _boxes(text)
    for name in [f"door{i}" for i in range(1, 6)] + ["goal1", "goal2"]:
        assert _box(chip, name) == boxes[name]
    keys = dict((m[0], (float(m[1]), float(m[2]))) for m in re.findall(rf"(key\d) \(({NUMBER}), ({NUMBER})\)", text))
    for name, (cx, cy) in keys.items():
        assert _box(chip, name) == pytest.approx((cx - 0.55, cx + 0.55, cy - 0.55, cy + 0.55))
    # centre lines, thickened to 0.2 across their length and kept inside the map (bounds 0..8)
    lines = re.findall(rf"([xy])=({NUMBER}) for ([xy]) in \[({NUMBER}), ({NUMBER})\]", text)
    boundary = [("x", 0, "y", 0, 8), ("x", 8, "y", 0, 8), ("y", 0, "x", 0, 8), ("y", 8, "x", 0, 8)]
    expected = set()
    for axis, at, _, lo, hi in boundary + [(a, float(v), b, float(l), float(h)) for a, v, b, l, h in lines]:
        across = (max(0.0, float(at) - 0.1), min(8.0, float(at) + 0.1))
        along = (float(lo), float(hi))
        box = (*across, *along) if axis == "x" else (*along, *across)
        expected.add(tuple(round(v, 9) for v in box))
    walls = {tuple(round(v, 9) for v in r.box.as_list()) for r in chip.regions if r.kind == "wall"}
    assert len(lines) == 5 and walls == expected
    for i in range(1, 6):
        rule = re.search(rf"`(\(\(not in\(door_i\)\) until in\(key_i\)\) or always\(not in\(door_i\)\))`", text)[1]
        written = rule.replace("door_i", f"door{i}").replace("key_i", f"key{i}")
        assert chip.region(f"door{i}") and chip.rules[i].stl.replace(" ", "") == written.replace(" ", "")
