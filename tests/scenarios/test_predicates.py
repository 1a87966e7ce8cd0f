import numpy as np
import pytest

from app.domain import TimedWaypoint
from app.scenarios import load_scenario, load_scenario_file
from app.stl import DistancePredicate, InRegion, Signal, parse, robustness, robustness_signal
from tests.utils.scenario_files import VALID


def _random_signal(seed: int, bounds=(0, 10, 0, 10), n=400) -> Signal:
    rng = np.random.default_rng(seed)
    x = rng.uniform(bounds[0] - 1, bounds[1] + 1, n)
    y = rng.uniform(bounds[2] - 1, bounds[3] + 1, n)
    return Signal.from_samples(np.arange(n) * 0.1, x, y)


@pytest.mark.parametrize("name", ["household", "chip", "navigation"])
def test_in_region_has_the_robustness_of_the_strict_inequalities(name):
    scenario = load_scenario(name)
    signal = _random_signal(hash(name) % 1000, scenario.bounds.as_list())
    for region in scenario.regions:
        named = scenario.parse(f"in({region.name})")
        assert isinstance(named, InRegion) and named.name == region.name
        b = region.box
        written = parse(f"x > {b.x_min} and x < {b.x_max} and y > {b.y_min} and y < {b.y_max}")
        np.testing.assert_array_equal(robustness_signal(named, signal), robustness_signal(written, signal))
        expected = np.minimum.reduce([signal.x - b.x_min, b.x_max - signal.x, signal.y - b.y_min, b.y_max - signal.y])
        np.testing.assert_allclose(robustness_signal(named, signal), expected)


def test_inequality_text_of_a_box_is_the_authors_form():
    living = load_scenario("household").region("LivingRoom")
    assert living.box.inequality_text() == "(x > 2 and x < 5 and y > 3 and y < 6)"
    assert load_scenario("household").region("RestRoom").box.inequality_text() == "(x > 0 and x < 3 and y > 7.5 and y < 10)"


def test_polygon_region_is_a_signed_distance_positive_inside(scenario_folder):
    scenario = load_scenario_file(scenario_folder(VALID))
    nook = scenario.regions_table()["Nook"]  # the unit square [3, 4] x [2, 3] as a polygon
    assert isinstance(nook, DistancePredicate)
    points = np.array([[3.5, 2.5], [3.9, 2.5], [3.0, 2.5], [2.0, 2.5], [5.0, 4.0]])
    signal = Signal.from_samples(np.arange(len(points)) * 0.1, points[:, 0], points[:, 1])
    np.testing.assert_allclose(robustness_signal(scenario.parse("in(Nook)"), signal), [0.5, 0.1, 0.0, -1.0, -np.sqrt(2)])


def test_min_feature_size_is_the_thinnest_region():
    assert load_scenario("household").min_feature_size == 1.0  # the Kitchen is 1 m wide
    assert load_scenario("chip").min_feature_size == 0.1  # boundary walls, inner half inside the map
    assert load_scenario("navigation").min_feature_size == 0.4  # O7


def _timed(points):
    return Signal.from_timed_waypoints([TimedWaypoint(x=x, y=y, t=t) for x, y, t in points], period=0.1, max_step=0.02)


def test_chip_spec_refuses_a_door_before_its_key():
    chip = load_scenario("chip")
    through_door1 = [(4.5, 2, 0), (2.6, 0.55, 1.5), (1.0, 1.0, 3)]  # straight to key3 through door1
    with_key1 = [(4.5, 2, 0), (5, 1, 1), (2.6, 0.55, 2.5), (1.0, 1.0, 4)]
    goal = "eventually in(key3)"
    assert robustness(chip.parse(goal), _timed(through_door1)) > 0
    assert robustness(chip.spec(goal), _timed(through_door1)) < 0
    assert robustness(chip.spec(goal), _timed(with_key1)) > 0


def test_chip_spec_refuses_touching_a_wall():
    chip = load_scenario("chip")
    up_the_corridor = [(4.5, 2, 0), (5.0, 5.5, 2), (4.5, 2, 4)]  # nearest wall: wall5, 0.4 above
    assert robustness(chip.spec("true"), _timed(up_the_corridor)) == pytest.approx(0.4)
    into_wall7 = [(4.5, 2, 0), (3.0, 4.0, 1), (4.5, 2, 2)]  # the centre line of wall7
    assert robustness(chip.spec("true"), _timed(into_wall7)) == pytest.approx(-0.1)


def test_navigation_spec_needs_three_seconds_of_charge_before_a_goal():
    navigation = load_scenario("navigation")
    goal = "eventually in(G4)"
    rushed = [(1, 1, 0), (0.8, 4.8, 2), (0.8, 4.8, 4), (2.0, 6.0, 5), (5.5, 5.2, 8)]  # only 2 s in C1
    charged = [(1, 1, 0), (0.8, 4.8, 2), (0.8, 4.8, 5.6), (2.0, 6.0, 6.5), (5.5, 5.2, 9.0)]
    assert robustness(navigation.spec(goal), _timed(rushed)) < 0
    assert robustness(navigation.spec(goal), _timed(charged)) > 0


def test_spec_without_rules_is_the_instruction_itself():
    household = load_scenario("household")
    assert household.spec("eventually in(Kitchen)") == household.parse("eventually in(Kitchen)")
