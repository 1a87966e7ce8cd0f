"""The case library for motional verification, read from `scenarios/controller_cases/*.yaml`.

One file per robot model: it names the model (`robot: {kind, dt, v_max, w_max}`) and lists cases.
A case is a start pose, timed waypoints (after the start), a duration and an STL spec written in x and
y, or with `in(Name)` over the regions of an optional `scenario`. See unicycle.yaml for the format.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, ValidationError, model_validator

from app.core.paths import SCENARIOS_DIR
from app.domain import Pose, TimedWaypoint
from app.robot import RobotKinematics

CASES_FOLDER = SCENARIOS_DIR / "controller_cases"
COVERAGE = ("sharp_turn", "reversal", "dwell", "tight_deadline", "long_leg", "facing_away", "obstacle")


class CaseLibraryError(ValueError):
    """A case file is missing or invalid, or no file matches a robot model; the message names which."""


class ControllerCase(BaseModel):
    """One typical situation a controller must handle (timed waypoints plus the STL spec they must meet)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=64)
    covers: tuple[Literal[COVERAGE], ...] = ()  # type: ignore[valid-type]
    description: str = ""
    scenario: str | None = None
    start: tuple[FiniteFloat, FiniteFloat, FiniteFloat]
    waypoints: tuple[tuple[FiniteFloat, FiniteFloat, FiniteFloat], ...] = Field(min_length=1)
    duration: float = Field(gt=0, le=600)
    spec: str = Field(min_length=1)

    @model_validator(mode="after")
    def _times_ordered(self) -> ControllerCase:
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
    """The cases for one robot model, from one file."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    robot: RobotKinematics
    cases: tuple[ControllerCase, ...] = Field(min_length=1)
    path: Path | None = None

    @model_validator(mode="after")
    def _unique_names(self) -> CaseLibrary:
        names = [case.name for case in self.cases]
        duplicates = sorted({name for name in names if names.count(name) > 1})
        if duplicates:
            raise ValueError(f"case names must be unique; repeated: {', '.join(duplicates)}")
        return self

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
    directory = Path(folder) if folder is not None else CASES_FOLDER
    if not directory.is_dir():
        raise CaseLibraryError(f"the controller case folder {directory} does not exist")
    return [load_case_file(path) for path in sorted(directory.glob("*.yaml"))]


def load_case_library(robot: RobotKinematics, folder: Path | str | None = None) -> CaseLibrary:
    """The case library for `robot`'s kinematics (exact dt, v_max and w_max); `CaseLibraryError` if none."""
    kinematics = robot.kinematics()
    return _library_for(kinematics, str(Path(folder)) if folder is not None else None)


@functools.lru_cache(maxsize=32)
def _library_for(kinematics: RobotKinematics, folder: str | None) -> CaseLibrary:
    libraries = list_case_libraries(folder)
    for library in libraries:
        if library.robot.matches(kinematics):
            return library
    known = ", ".join(f"{lib.robot.describe()} in {lib.path.name}" for lib in libraries) or "none"
    raise CaseLibraryError(
        f"no controller case library for {kinematics.describe()}; the libraries are: {known}. "
        f"Add a case file for this robot to {Path(folder) if folder else CASES_FOLDER}."
    )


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
