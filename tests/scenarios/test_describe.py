import copy

from app.scenarios import load_scenario, load_scenario_file
from tests.utils.scenario_files import VALID


def test_describe_lists_every_region_colour_box_rule_and_robot_limit():
    for name in ("household", "chip", "navigation"):
        scenario = load_scenario(name)
        text = scenario.describe()
        for region in scenario.regions:
            assert f"- {region.name} ({region.kind}, {region.colour}): box {region.box.to_text()}" in text
        for rule in scenario.rules:
            assert rule.stl in text
        assert "speed at most 3 m/s" in text and "turn rate at most 5 rad/s" in text


def test_describe_household_shows_the_authors_boxes():
    text = load_scenario("household").describe()
    assert "- LivingRoom (room, blue): box (2, 5, 3, 6)" in text
    assert "- RestRoom (room, yellow): box (0, 3, 7.5, 10)" in text
    assert "Standing rules: none." in text
    assert "starts at (1, 3) heading 1 rad" in text


def test_describe_follows_the_data(scenario_folder):
    data = copy.deepcopy(VALID)
    data["regions"][0].update(name="Workbench", colour="orange", box=[1, 2.25, 1, 2])
    data["robot"]["v_max"] = 0.7
    scenario = load_scenario_file(scenario_folder(data))
    text = scenario.describe()
    assert scenario.describe() is text  # written once per scenario, which is frozen
    assert "- Workbench (room, orange): box (1, 2.25, 1, 2)" in text and "Bench (" not in text
    assert "speed at most 0.7 m/s" in text
    assert "- Nook (goal, green): polygon [(3, 2), (4, 2), (4, 3), (3, 3)]" in text
    assert "- avoid_pillar: never touch the pillar: always not in(Pillar)" in text
