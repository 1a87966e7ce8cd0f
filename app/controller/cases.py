"""The case library for motional verification: generated for a robot's limits and map, or pinned in a file.

`app.controller.case_generator.load_case_library(robot, folder, scenario=...)` is what verification
uses: a case file in `folder` whose robot matches exactly pins the library (the operator's choice);
otherwise the library is generated for the robot's limits and the scenario's map, so every robot the
scenario schema admits has one. This module is the format and the files. A case is a start pose, timed waypoints (after the start), a
duration and an STL spec written in x and y, or with `in(Name)` over the regions the case carries in
`regions` (a generated map case) or over an optional bundled `scenario`'s (a file case). The bundled
file `scenarios/controller_cases/unicycle.yaml` (hand-written cases for the built-in robot) shows the
format; it is loaded only when pinned.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import shapely
import yaml
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, ValidationError, model_validator

from app.core.paths import SCENARIOS_DIR
from app.domain import Pose, TimedWaypoint
from app.robot import RobotKinematics
from app.scenarios import Box, PolygonShape, signed_distance
from app.stl import DistancePredicate, Formula, parse

BUNDLED_CASES_FOLDER = SCENARIOS_DIR / "controller_cases"
COVERAGE = ("sharp_turn", "reversal", "dwell", "tight_deadline", "long_leg", "facing_away", "obstacle")


class CaseLibraryError(ValueError):
    """A case file is missing or invalid, or a robot's cases would not fit the library's bounds; the message
    names which."""


class CaseRegion(BaseModel):
    """A named region a case's spec refers to as `in(Name)`: a box `[x_min, x_max, y_min, y_max]` or a polygon.

    A case carries the geometry itself, so its spec means the same wherever the case is used and the
    controller cache key (which hashes the cases) changes when the map's geometry does.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)
    box: tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat] | None = None
    polygon: tuple[tuple[FiniteFloat, FiniteFloat], ...] | None = None

    @model_validator(mode="after")
    def _one_shape(self) -> CaseRegion:
        if (self.box is None) == (self.polygon is None):
            raise ValueError(f"region {self.name}: give exactly one of `box` and `polygon`")
        if self.box is not None:
            Box.model_validate(list(self.box))  # raises unless x_min < x_max and y_min < y_max
        elif self.polygon is not None:
            PolygonShape.model_validate([list(vertex) for vertex in self.polygon])  # raises unless simple
        return self

    def formula(self) -> Formula:
        """What `in(Name)` stands for: the box's strict inequalities, or the signed distance to the polygon."""
        if self.box is not None:
            return parse(Box.model_validate(list(self.box)).inequality_text())
        return DistancePredicate(self.name, signed_distance(shapely.Polygon(self.polygon)))


class ControllerCase(BaseModel):
    """One typical situation a controller must handle (timed waypoints plus the STL spec they must meet)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)
    covers: tuple[Literal[COVERAGE], ...] = ()  # type: ignore[valid-type]
    description: str = ""
    scenario: str | None = None
    regions: tuple[CaseRegion, ...] = ()
    start: tuple[FiniteFloat, FiniteFloat, FiniteFloat]
    waypoints: tuple[tuple[FiniteFloat, FiniteFloat, FiniteFloat], ...] = Field(min_length=1)
    duration: float = Field(gt=0, le=600)
    spec: str = Field(min_length=1)

    @model_validator(mode="after")
    def _times_ordered(self) -> ControllerCase:
        if self.scenario is not None and self.regions:
            raise ValueError("give `scenario` or `regions` for in(Name), not both")
        times = [t for _, _, t in self.waypoints]
        if any(b < a for a, b in zip(times, times[1:])) or times[0] < 0:
            raise ValueError("waypoint times must be >= 0 and non-decreasing")
        if times[-1] > self.duration:
            raise ValueError(f"the duration {self.duration:g} s ends before the last waypoint (t = {times[-1]:g} s)")
        return self

    @property
    def start_pose(self) -> Pose:
        return Pose(x=self.start[0], y=self.start[1], theta=self.start[2])

    @property
    def timed_waypoints(self) -> list[TimedWaypoint]:
        return [TimedWaypoint(x=x, y=y, t=t) for x, y, t in self.waypoints]


class CaseLibrary(BaseModel):
    """The cases for one robot model: from a file (`path`) or generated (`generated_for` names the map)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot: RobotKinematics
    cases: tuple[ControllerCase, ...] = Field(min_length=1)
    path: Path | None = None
    generated_for: str | None = None

    @model_validator(mode="after")
    def _unique_names(self) -> CaseLibrary:
        names = [case.name for case in self.cases]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise ValueError(f"case names must be unique; repeated: {', '.join(duplicates)}")
        return self

    def origin(self) -> str:
        """Where the cases come from, for reports: the file, or what they were generated for."""
        if self.path is not None:
            return f"pinned cases from {self.path.name}"
        return f"cases generated for {self.generated_for or 'this robot'}"

    def case(self, name: str) -> ControllerCase:
        for case in self.cases:
            if case.name == name:
                return case
        raise KeyError(name)


def load_case_file(path: Path | str) -> CaseLibrary:
    """One case file, validated; `CaseLibraryError` names the file and the field."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CaseLibraryError(f"{path}: cannot read the case file: {exc}") from None
    if not isinstance(data, dict):
        raise CaseLibraryError(f"{path}: a case file is a mapping with `robot` and `cases`")
    try:
        return CaseLibrary.model_validate({**data, "path": path})
    except ValidationError as exc:
        problems = "; ".join(
            f"{_location(data, error['loc'])}: {error['msg']}" for error in exc.errors(include_url=False)
        )
        raise CaseLibraryError(f"{path}: {problems}") from None


def list_case_libraries(folder: Path | str | None = None) -> list[CaseLibrary]:
    """Every case file in `folder` (default: the bundled `scenarios/controller_cases/`)."""
    directory = Path(folder) if folder is not None else BUNDLED_CASES_FOLDER
    if not directory.is_dir():
        raise CaseLibraryError(f"the controller case folder {directory} does not exist")
    return [load_case_file(path) for path in sorted(directory.glob("*.yaml"))]


def _location(data: dict, loc: tuple) -> str:
    parts = []
    node: Any = data
    for key in loc:
        if isinstance(key, int) and isinstance(node, list) and key < len(node) and isinstance(node[key], dict):
            parts.append(f"case {node[key].get('name', key)!r}" if "name" in node[key] else f"[{key}]")
            node = node[key]
            continue
        parts.append(str(key))
        node = node.get(key) if isinstance(node, dict) else None
    return ".".join(parts)
