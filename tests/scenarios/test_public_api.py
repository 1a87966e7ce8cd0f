import app.scenarios


def test_public_names_are_exactly_the_documented_ones():
    assert sorted(app.scenarios.__all__) == [
        "Box", "Difficulty", "ExampleFormula", "GUIDE", "InstructionRow", "PolygonShape", "Region", "RegionKind",
        "RobotModel", "Rule", "SOLID_KINDS", "Scenario", "ScenarioError", "ScenarioInvalid", "ScenarioLimits",
        "UnknownScenario",
        "canonical_document", "content_hash", "example_formulas", "list_scenarios", "load_instructions",
        "load_scenario", "load_scenario_file", "read_document", "read_document_file",
        "scenario_names", "scenarios_dir", "signed_distance", "validate_document",
    ]
    for name in app.scenarios.__all__:
        assert getattr(app.scenarios, name) is not None
