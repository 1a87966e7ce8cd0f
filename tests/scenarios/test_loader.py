import copy
import re

import pytest

from app.core.paths import SCENARIOS_DIR
from tests.utils.paths import REPO_ROOT
from app.scenarios import ScenarioError, UnknownScenario, list_scenarios, load_scenario, scenario_names
from tests.utils.scenario_files import VALID


def test_load_scenario_reads_the_three_reference_scenarios():
    assert [s.name for s in list_scenarios()] == ["chip", "household", "navigation"]
    household, chip, navigation = (load_scenario(n) for n in ("household", "chip", "navigation"))
    assert len(household.regions) == 8 and household.rules == []
    assert {r.kind for r in chip.regions} == {"wall", "door", "key", "goal"}
    assert [r.name for r in chip.rules] == ["no_wall_contact"] + [f"door{i}_needs_key{i}" for i in range(1, 6)]
    assert [r.name for r in navigation.rules] == ["avoid_obstacles", "charge_before_goals"]
    assert (household.robot.start.x, household.robot.start.y, household.robot.start.theta) == (1, 3, 1.0)


def test_load_scenario_reads_a_dropped_in_file_from_argument_and_setting(scenario_folder, monkeypatch):
    scenario_folder(VALID)
    assert load_scenario("lab", scenario_folder.folder).title == "Lab"
    monkeypatch.setenv("T3_SCENARIOS_DIR", str(scenario_folder.folder))
    assert scenario_names() == ["lab"]
    assert load_scenario("lab").region("Nook").kind == "goal"


def test_load_scenario_unknown_name_suggests_close_names():
    with pytest.raises(UnknownScenario) as caught:
        load_scenario("hosehold")
    assert str(caught.value) == f"{SCENARIOS_DIR}: unknown scenario 'hosehold'. Did you mean 'household'?"
    assert isinstance(caught.value, LookupError)


def test_region_lookup_unknown_name_suggests_close_names():
    with pytest.raises(KeyError, match=r"unknown region 'LivingRom' in scenario 'household'. Did you mean 'LivingRoom'"):
        load_scenario("household").region("LivingRom")


def _broken(change):
    data = copy.deepcopy(VALID)
    change(data)
    return data


BROKEN = {
    "unknown kind": (
        _broken(lambda d: d["regions"][0].update(kind="sofa")),
        "region 'Bench', field 'kind': Input should be 'room', 'wall', 'door', 'key', 'goal', 'obstacle' or 'charger' (got 'sofa')",
    ),
    "duplicate name": (
        _broken(lambda d: d["regions"].append({"name": "Bench", "kind": "room", "colour": "red", "box": [0, 1, 2, 3]})),
        "region 'Bench', field 'name': duplicate region name (region names must be unique)",
    ),
    "region outside bounds": (
        _broken(lambda d: d["regions"][1].update(box=[2.5, 4.5, 0, 1])),
        "region 'Pillar', field 'box': the region (2.5, 4.5, 0, 1) reaches outside the map bounds (0, 4, 0, 3)",
    ),
    "box with three numbers": (
        _broken(lambda d: d["regions"][0].update(box=[1, 2, 1])),
        "region 'Bench', field 'box': a box is [x_min, x_max, y_min, y_max]: expected 4 numbers, got 3",
    ),
    "box upside down": (
        _broken(lambda d: d["regions"][0].update(box=[2, 1, 1, 2])),
        "region 'Bench', field 'box': x_min (2) must be less than x_max (1)",
    ),
    "box with a word": (
        _broken(lambda d: d["regions"][0].update(box=[1, "two", 1, 2])),
        "region 'Bench', field 'box.x_max': Input should be a valid number, unable to parse string as a number (got 'two')",
    ),
    "no shape": (
        _broken(lambda d: d["regions"][0].pop("box")),
        "region 'Bench', field 'box': give exactly one of `box` and `polygon`",
    ),
    "self-crossing polygon": (
        _broken(lambda d: d["regions"][2].update(polygon=[[3, 2], [4, 3], [4, 2], [3, 3]])),
        "region 'Nook', field 'polygon': the polygon is not simple (Self-intersection[3.5 2.5])",
    ),
    "start outside bounds": (
        _broken(lambda d: d["robot"]["start"].update(x=9)),
        "field 'robot.start': the start (9, 0.5) lies outside the map bounds (0, 4, 0, 3)",
    ),
    "missing robot limit": (
        _broken(lambda d: d["robot"].pop("v_max")),
        "field 'robot.v_max': Field required",
    ),
    "misspelt field": (
        _broken(lambda d: d["regions"][0].update(color="blue")),
        "region 'Bench', field 'color': Extra inputs are not permitted",
    ),
    "bad STL in a rule": (
        _broken(lambda d: d["rules"][0].update(stl="always not in(Pillar")),
        "rule 'avoid_pillar', field 'stl': ",
    ),
    "unknown region in a rule": (
        _broken(lambda d: d["rules"][0].update(stl="always not in(Piller)")),
        "rule 'avoid_pillar', field 'stl': ",
    ),
    "name differs from file": (_broken(lambda d: d.update(name="kitchen")), "field 'name': the name 'kitchen' must match the file name 'lab'"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_load_scenario_refuses_a_broken_file_naming_file_region_and_field(scenario_folder, case):
    data, expected = BROKEN[case]
    path = scenario_folder(data)
    with pytest.raises(ScenarioError) as caught:
        load_scenario("lab", scenario_folder.folder)
    assert caught.value.file == path
    if expected.endswith(": "):  # STL errors: the parser's own message follows
        assert str(caught.value).startswith(f"{path}, {expected}")
    else:
        assert str(caught.value) == f"{path}, {expected}"


def test_load_scenario_rule_errors_carry_the_parser_message(scenario_folder):
    scenario_folder(BROKEN["unknown region in a rule"][0])
    with pytest.raises(ScenarioError) as caught:
        load_scenario("lab", scenario_folder.folder)
    assert caught.value.rule == "avoid_pillar" and caught.value.field == "stl"
    assert "unknown region 'Piller'" in str(caught.value) and "Did you mean 'Pillar'?" in str(caught.value)


def test_load_scenario_refuses_invalid_yaml_with_its_line(scenario_folder):
    path = scenario_folder("name: lab\nregions: [\n  {name: a\n")
    with pytest.raises(ScenarioError, match=re.escape(f"{path}:")) as caught:
        load_scenario("lab", scenario_folder.folder)
    assert caught.value.line is not None and "not valid YAML" in str(caught.value)


def test_scenarios_code_names_no_particular_scenario():
    source = "\n".join(p.read_text() for p in (REPO_ROOT / "app" / "scenarios").glob("*.py"))
    for name in scenario_names():
        assert not re.search(rf"\b{name}\b", source), f"app/scenarios names the scenario {name!r}"


def test_load_scenario_reads_json_files_too(tmp_path):
    import json

    (tmp_path / "lab.json").write_text(json.dumps(VALID))
    assert load_scenario("lab", tmp_path).rules[0].name == "avoid_pillar"
    (tmp_path / "lab.yaml").write_text(json.dumps(VALID))
    with pytest.raises(ScenarioError, match="two files define scenario 'lab': lab.json and lab.yaml"):
        load_scenario("lab", tmp_path)


def test_navigation_says_what_its_charging_rule_requires():
    """The description promises nothing the rules do not check: any station satisfies the charging rule."""
    navigation = load_scenario("navigation")
    rule = next(rule for rule in navigation.rules if rule.name == "charge_before_goals")
    assert "in(C1) or in(C2) or in(C3)" in rule.stl
    text = " ".join(navigation.description.split())
    assert "nearest" not in text.replace("no rule asks for the nearest one", "")
    assert "Any of the stations C1, C2 and C3 will do" in text
