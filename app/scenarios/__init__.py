"""Scenarios as data: schema, loader, region predicates, prompt self-description, instruction sets.

Scenario files live in `scenarios/` (or `$T3_SCENARIOS_DIR`, or a `folder` argument); see
`app.scenarios._schema` for the file format and `app.scenarios._predicates` for what `in(Name)` means.
"""

from app.scenarios._errors import ScenarioError, UnknownScenario
from app.scenarios._examples import GUIDE, ExampleFormula, example_formulas
from app.scenarios._instructions import Difficulty, InstructionRow, load_instructions
from app.scenarios._loader import list_scenarios, load_scenario, load_scenario_file, scenario_names, scenarios_dir
from app.scenarios._predicates import signed_distance
from app.scenarios._scenario import Scenario
from app.scenarios._schema import SOLID_KINDS, Box, PolygonShape, Region, RegionKind, RobotModel, Rule
from app.scenarios._validation import (
    ScenarioInvalid,
    ScenarioLimits,
    canonical_document,
    content_hash,
    read_document,
    read_document_file,
    validate_document,
)

__all__ = [
    "Box",
    "Difficulty",
    "ExampleFormula",
    "GUIDE",
    "InstructionRow",
    "PolygonShape",
    "Region",
    "RegionKind",
    "RobotModel",
    "Rule",
    "SOLID_KINDS",
    "Scenario",
    "ScenarioError",
    "ScenarioInvalid",
    "ScenarioLimits",
    "UnknownScenario",
    "canonical_document",
    "content_hash",
    "example_formulas",
    "list_scenarios",
    "load_instructions",
    "load_scenario",
    "load_scenario_file",
    "read_document",
    "read_document_file",
    "scenario_names",
    "scenarios_dir",
    "signed_distance",
    "validate_document",
]
