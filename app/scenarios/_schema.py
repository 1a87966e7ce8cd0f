"""The scenario file schema: bounds, robot model, named regions and standing rules.

A box is written `[x_min, x_max, y_min, y_max]` (metres). Its predicate `in(Name)` is the conjunction
of strict inequalities `x > x_min and x < x_max and y > y_min and y < y_max`, the form the T3 authors'
data uses, so the named and the written-out predicate have identical robustness. A polygon is written
as its vertices `[[x, y], ...]`; its predicate is the signed distance to its boundary (positive
inside), see `app.scenarios._predicates`.
"""

import difflib
import math
from typing import Literal

import shapely
import shapely.ops
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

from app.domain import Pose
from app.robot import RobotKinematics

RegionKind = Literal["room", "wall", "door", "key", "goal", "obstacle", "charger"]
# The kinds no robot can stand inside, whatever a formula says.
SOLID_KINDS: frozenset[RegionKind] = frozenset({"wall", "obstacle"})


class RegionProblem(ValueError):
    """A validation failure that knows which region (or rule) and which field it concerns, and its kind
    (`code`, the problem type the API answers with)."""

    def __init__(
        self, message: str, *, region: str | None = None, rule: str | None = None, field: str | None = None,
        code: str = "scenario-invalid",
    ):
        super().__init__(message)
        self.message = message
        self.region = region
        self.rule = rule
        self.field = field
        self.code = code


def format_number(value: float) -> str:
    """Shortest text that reads back as the same float, without a trailing `.0` (10.0 -> "10")."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


class Box(BaseModel):
    """An axis-aligned box; the interior (strict inequalities) is the region."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, value):
        if isinstance(value, (list, tuple)):
            if len(value) != 4:
                raise ValueError(f"a box is [x_min, x_max, y_min, y_max]: expected 4 numbers, got {len(value)}")
            return dict(zip(("x_min", "x_max", "y_min", "y_max"), value))
        return value

    @model_validator(mode="after")
    def _ordered(self) -> "Box":
        for name, number in self.as_dict().items():
            if not math.isfinite(number):
                raise ValueError(f"{name} must be a finite number, got {number}")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min ({format_number(self.x_min)}) must be less than x_max ({format_number(self.x_max)})")
        if not self.y_min < self.y_max:
            raise ValueError(f"y_min ({format_number(self.y_min)}) must be less than y_max ({format_number(self.y_max)})")
        return self

    def as_dict(self) -> dict[str, float]:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}

    def as_list(self) -> list[float]:
        return [self.x_min, self.x_max, self.y_min, self.y_max]

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x_min + self.x_max) / 2, (self.y_min + self.y_max) / 2)

    def inequality_text(self) -> str:
        """The authors' form: `(x > x_min and x < x_max and y > y_min and y < y_max)`."""
        x0, x1, y0, y1 = (format_number(v) for v in self.as_list())
        return f"(x > {x0} and x < {x1} and y > {y0} and y < {y1})"

    def to_text(self) -> str:
        return "(" + ", ".join(format_number(v) for v in self.as_list()) + ")"

    @property
    def geometry(self) -> shapely.Polygon:
        return shapely.box(self.x_min, self.y_min, self.x_max, self.y_max)


class PolygonShape(BaseModel):
    """A simple polygon given by its vertices (at least three, not closed, no self-intersection)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    vertices: list[tuple[float, float]]

    @model_validator(mode="before")
    @classmethod
    def _from_list(cls, value):
        return {"vertices": value} if isinstance(value, (list, tuple)) else value

    @model_validator(mode="after")
    def _simple(self) -> "PolygonShape":
        if len(self.vertices) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {len(self.vertices)}")
        polygon = shapely.Polygon(self.vertices)
        if not polygon.is_valid or polygon.area <= 0:
            raise RegionProblem(
                f"the polygon is not simple ({shapely.is_valid_reason(polygon)})", code="polygon-not-simple"
            )
        return self

    def to_text(self) -> str:
        return "[" + ", ".join(f"({format_number(x)}, {format_number(y)})" for x, y in self.vertices) + "]"

    @property
    def geometry(self) -> shapely.Polygon:
        return shapely.Polygon(self.vertices)


class Region(BaseModel):
    """A named area of the map. Exactly one of `box` and `polygon` is given."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)
    kind: RegionKind
    colour: str = Field(min_length=1, max_length=32)
    description: str | None = None
    box: Box | None = None
    polygon: PolygonShape | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> "Region":
        if (self.box is None) == (self.polygon is None):
            raise RegionProblem("give exactly one of `box` and `polygon`", region=self.name, field="box")
        return self

    @property
    def shape(self) -> Box | PolygonShape:
        return self.box if self.box is not None else self.polygon  # type: ignore[return-value]

    @property
    def geometry(self) -> shapely.Polygon:
        return self.shape.geometry

    @property
    def centre(self) -> tuple[float, float]:
        """A point well inside: the box centre, or the polygon's pole of inaccessibility."""
        if self.box is not None:
            return self.box.centre
        point = shapely.ops.polylabel(self.geometry, tolerance=1e-3)
        return (point.x, point.y)

    @property
    def thinnest(self) -> float:
        """Diameter of the largest disc inside the region (a box: its shorter side)."""
        if self.box is not None:
            return min(self.box.x_max - self.box.x_min, self.box.y_max - self.box.y_min)
        geometry = self.geometry
        return 2 * geometry.boundary.distance(shapely.ops.polylabel(geometry, tolerance=1e-3))


class RobotModel(RobotKinematics):
    """The robot the planners plan for: its kinematics and where it starts."""

    start: Pose


class Rule(BaseModel):
    """A standing rule: STL that every plan in the scenario must satisfy, whatever the instruction."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)
    description: str = Field(min_length=1)
    stl: str = Field(min_length=1)


class ScenarioData(BaseModel):
    """What a scenario file holds, validated; `Scenario` adds the STL view on top."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_-]*$", max_length=64)
    title: str = Field(min_length=1)
    description: str = ""
    bounds: Box
    robot: RobotModel
    regions: list[Region] = Field(min_length=1)
    rules: list[Rule] = Field(default_factory=list)

    _by_name: dict[str, Region] = PrivateAttr(default_factory=dict)

    @field_validator("regions")
    @classmethod
    def _unique_names(cls, regions: list[Region]) -> list[Region]:
        seen: set[str] = set()
        for region in regions:
            if region.name in seen:
                raise RegionProblem(
                    "duplicate region name (region names must be unique)", region=region.name,
                    field="name", code="duplicate-name",
                )
            seen.add(region.name)
        return regions

    @field_validator("rules")
    @classmethod
    def _unique_rule_names(cls, rules: list[Rule]) -> list[Rule]:
        seen: set[str] = set()
        for rule in rules:
            if rule.name in seen:
                raise RegionProblem(
                    "duplicate rule name (rule names must be unique)", rule=rule.name, field="name",
                    code="duplicate-name",
                )
            seen.add(rule.name)
        return rules

    @model_validator(mode="after")
    def _inside_bounds(self) -> "ScenarioData":
        area = self.bounds.geometry
        for region in self.regions:
            if not area.covers(region.geometry):
                raise RegionProblem(
                    f"the region {region.shape.to_text()} reaches outside the map bounds {self.bounds.to_text()}",
                    region=region.name,
                    field="box" if region.box is not None else "polygon",
                    code="region-outside-bounds",
                )
        start = self.robot.start
        if not area.covers(shapely.Point(start.x, start.y)):
            raise RegionProblem(
                f"the start ({format_number(start.x)}, {format_number(start.y)}) lies outside the map bounds "
                f"{self.bounds.to_text()}",
                field="robot.start",
                code="start-outside-bounds",
            )
        self._by_name = {region.name: region for region in self.regions}
        return self

    def region(self, name: str) -> Region:
        """The region called `name`; KeyError with a "Did you mean ...?" hint otherwise."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(unknown_name_message("region", name, list(self._by_name), self.name)) from None

    @property
    def min_feature_size(self) -> float:
        """The thinnest region dimension: a signal must be sampled finer than this to see every region."""
        return round(min(region.thinnest for region in self.regions), 9)


def unknown_name_message(what: str, name: str, known: list[str], scenario: str | None = None) -> str:
    where = f" in scenario '{scenario}'" if scenario else ""
    message = f"unknown {what} '{name}'{where}"
    close = difflib.get_close_matches(name, known, n=3, cutoff=0.5)
    if close:
        message += ". Did you mean " + " or ".join(f"'{c}'" for c in close) + "?"
    else:
        message += ". Known: " + ", ".join(known)
    return message
