import app.scenarios


def test_public_names_are_exactly_the_documented_ones():
    assert sorted(app.scenarios.__all__) == [
        "Box", "Difficulty", "ExampleFormula", "GUIDE", "InstructionRow", "PolygonShape", "Region", "RegionKind",
        "RobotModel", "Rule", "Scenario", "ScenarioError", "UnknownScenario", "example_formulas", "list_scenarios",
        "load_instructions", "load_scenario", "load_scenario_file", "nearest_region", "scenario_names",
        "scenarios_dir", "signed_distance",
    ]
    for name in app.scenarios.__all__:
        assert getattr(app.scenarios, name) is not None
