"""`Scenario`: a validated scenario file plus its STL view (region table, standing rules, prompt text)."""

from pydantic import PrivateAttr

from app.scenarios._predicates import region_formula
from app.scenarios._schema import Box, ScenarioData, format_number
from app.stl import And, Formula, parse


class Scenario(ScenarioData):
    """A scenario: map bounds, robot, named regions and standing rules, ready for STL.

    `parse(stl)` reads an instruction's formula with `in(Name)` resolved to the region predicates;
    `spec(stl)` is that formula AND every standing rule, which is what a plan must satisfy.
    """

    _regions_table: dict[str, Formula] | None = PrivateAttr(default=None)
    _rule_formulas: dict[str, Formula] | None = PrivateAttr(default=None)
    _description: str | None = PrivateAttr(default=None)

    def regions_table(self) -> dict[str, Formula]:
        """Region name -> the formula `in(Name)` stands for (the `regions` argument of `app.stl.parse`)."""
        if self._regions_table is None:
            self._regions_table = {region.name: region_formula(region) for region in self.regions}
        return dict(self._regions_table)

    def parse(self, stl: str) -> Formula:
        """The formula `stl` over this scenario's regions; raises `app.stl.StlSyntaxError`."""
        return parse(stl, self.regions_table())

    def rule_formulas(self) -> dict[str, Formula]:
        """Rule name -> parsed standing rule."""
        if self._rule_formulas is None:
            self._rule_formulas = {rule.name: self.parse(rule.stl) for rule in self.rules}
        return dict(self._rule_formulas)

    def spec_text(self, stl: str) -> str:
        """The text of `spec(stl)`: the instruction's formula and every standing rule, conjoined."""
        if not self.rules:
            return stl
        return " and ".join(f"({text})" for text in [stl, *(rule.stl for rule in self.rules)])

    def spec(self, stl: str) -> Formula:
        """What a plan must satisfy: the instruction's formula AND every standing rule."""
        instruction = self.parse(stl)
        if not self.rules:
            return instruction
        return And((instruction, *self.rule_formulas().values()))

    def describe(self) -> str:
        """The environment block a planner prompt shows: map, robot, regions and standing rules (written once:
        the scenario is frozen)."""
        if self._description is None:
            self._description = self._environment()
        return self._description

    def _environment(self) -> str:
        robot = self.robot
        lines = [
            f"Scenario: {self.name} ({self.title})",
            *([self.description.strip()] if self.description.strip() else []),
            f"Map: x from {format_number(self.bounds.x_min)} to {format_number(self.bounds.x_max)} m, "
            f"y from {format_number(self.bounds.y_min)} to {format_number(self.bounds.y_max)} m.",
            f"Robot: {robot.kind}, starts at ({format_number(robot.start.x)}, {format_number(robot.start.y)}) "
            f"heading {format_number(robot.start.theta)} rad; speed at most {format_number(robot.v_max)} m/s, "
            f"turn rate at most {format_number(robot.w_max)} rad/s, time step {format_number(robot.dt)} s.",
            "Regions (box = (x_min, x_max, y_min, y_max); in(Name) holds strictly inside the box, i.e. "
            "x > x_min and x < x_max and y > y_min and y < y_max):",
        ]
        for region in self.regions:
            if isinstance(region.shape, Box):
                shape = f"box {region.shape.to_text()}"
            else:
                shape = f"polygon {region.shape.to_text()} (in(Name): signed distance to its boundary > 0)"
            note = f" - {region.description}" if region.description else ""
            lines.append(f"- {region.name} ({region.kind}, {region.colour}): {shape}{note}")
        if self.rules:
            lines.append("Standing rules (always part of the specification, in addition to the instruction):")
            lines.extend(f"- {rule.name}: {rule.description}: {rule.stl}" for rule in self.rules)
        else:
            lines.append("Standing rules: none.")
        return "\n".join(lines)
