"""Scenarios: the maps plans run in."""

from fastapi import APIRouter

from app.api.deps import ApiKeyDep, ScenariosDep
from app.api.problems import Problem, problem_responses
from app.api.schemas import ScenarioPublic, ScenariosPublic
from app.scenarios import Scenario, UnknownScenario, example_formulas

router = APIRouter(prefix="/scenarios", tags=["scenarios"])


def _public(scenario: Scenario) -> ScenarioPublic:
    return ScenarioPublic(
        name=scenario.name,
        title=scenario.title,
        description=scenario.description,
        bounds=scenario.bounds,
        robot=scenario.robot,
        regions=scenario.regions,
        rules=scenario.rules,
        environment=scenario.describe(),
        examples=example_formulas(scenario),
    )


@router.get("", responses=problem_responses(401))
def get_scenarios(caller: ApiKeyDep, scenarios: ScenariosDep) -> ScenariosPublic:
    """List the scenarios a plan may name."""
    data = [_public(scenario) for scenario in scenarios.all()]
    return ScenariosPublic(data=data, count=len(data))


@router.get("/{name}", responses=problem_responses(401, 404))
def get_scenario(name: str, caller: ApiKeyDep, scenarios: ScenariosDep) -> ScenarioPublic:
    """A scenario: bounds, robot, regions and standing rules."""
    try:
        return _public(scenarios.get(name))
    except UnknownScenario as exc:
        raise Problem(404, "unknown-scenario", exc.message, title="Unknown scenario") from None
