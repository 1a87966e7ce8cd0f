"""Example formulas for any scenario, made from its own regions (built-in maps and users' maps alike).

`example_formulas(scenario)` gives up to five formulas that plan as written on the LLM-free solver (the
tests check each built-in scenario's and an invented map's), the first over the region the robot can
reach soonest; the "send stl instead" advice of the CLI and the API quotes it. The guide to the language
is docs/formulas.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import shapely

from app.scenarios._scenario import Scenario
from app.scenarios._schema import SOLID_KINDS

_GATED_KINDS = frozenset({"door"})  # reachable, but often only after a key: no first choice for an example
GUIDE = "docs/formulas.md"


@dataclass(frozen=True)
class ExampleFormula:
    stl: str
    meaning: str


def _targets(scenario: Scenario) -> list:
    """Regions an example may send the robot to, nearest to the start first: neither solid nor where the
    robot stands, doors last (any region when there is no such one)."""
    start = shapely.Point(scenario.robot.start.x, scenario.robot.start.y)
    away = [r for r in scenario.regions if r.kind not in SOLID_KINDS and not r.geometry.covers(start)]
    return sorted(away or scenario.regions, key=lambda r: (r.kind in _GATED_KINDS, r.geometry.distance(start)))


def _window(scenario: Scenario, a: shapely.Geometry, b: shapely.Geometry) -> int:
    """A generous time window for one leg, in whole 5 s: room for detours, turns and waits."""
    distance = a.distance(b) + math.sqrt(b.area)  # into the region, not only to its edge
    return 5 * math.ceil((3.0 * distance / float(scenario.robot.v_max) + 10.0) / 5.0)


def example_formulas(scenario: Scenario) -> list[ExampleFormula]:
    """Five formulas over the scenario's regions (fewer on a map with one region to go to)."""
    targets = _targets(scenario)
    if not targets:
        return []
    start = shapely.Point(scenario.robot.start.x, scenario.robot.start.y)
    first = targets[0]
    reach = _window(scenario, start, first.geometry)
    a = first.name
    examples = [
        ExampleFormula(f"eventually[0,{reach}](in({a}))", f"be in {a} at some time within {reach} s"),
        ExampleFormula(
            f"eventually[0,{reach}](always[0,5](in({a})))", f"reach {a} within {reach} s and stay there for 5 s"
        ),
    ]
    if len(targets) < 2:
        return examples
    second = targets[1]
    b = second.name
    leg = _window(scenario, first.geometry, second.geometry)
    examples += [
        ExampleFormula(f"eventually(in({a})) and eventually(in({b}))", f"visit {a} and {b}, in either order"),
        ExampleFormula(
            f"(not in({b})) until in({a}) and eventually(in({b}))", f"visit {b}, but not before {a}"
        ),
        ExampleFormula(
            f"eventually[0,{reach}](in({a}) and eventually[0,{leg}](in({b}) and eventually[0,{leg}](in({a}))))",
            f"patrol: {a} within {reach} s, then {b} within {leg} s of that, then {a} again within {leg} s",
        ),
    ]
    return examples
