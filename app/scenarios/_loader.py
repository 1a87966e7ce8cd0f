"""Finding and loading scenario files: `<folder>/<name>.yaml` (or `.yml`, `.json`).

The folder is, in order: the `folder` argument, the `T3_SCENARIOS_DIR` environment setting, or the
repository's `scenarios/`. Adding a scenario is dropping a file there; no code names a scenario.
"""

import json
import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from app.core.paths import SCENARIOS_DIR
from app.scenarios._errors import ScenarioError, UnknownScenario
from app.scenarios._scenario import Scenario
from app.scenarios._schema import RegionProblem, unknown_name_message
from app.stl import StlSyntaxError

SCENARIO_SUFFIXES = (".yaml", ".yml", ".json")
FOLDER_SETTING = "T3_SCENARIOS_DIR"


def scenarios_dir(folder: Path | str | None = None) -> Path:
    """The scenarios folder: `folder`, else `$T3_SCENARIOS_DIR`, else the repository's `scenarios/`."""
    if folder is not None:
        return Path(folder)
    configured = os.environ.get(FOLDER_SETTING, "").strip()
    return Path(configured) if configured else SCENARIOS_DIR


def _scenario_files(folder: Path) -> dict[str, Path]:
    if not folder.is_dir():
        raise ScenarioError(
            f"the scenarios folder does not exist; create it or point {FOLDER_SETTING} at one", file=folder
        )
    files: dict[str, Path] = {}
    for path in sorted(folder.iterdir()):
        if path.is_file() and path.suffix in SCENARIO_SUFFIXES:
            if path.stem in files:
                raise ScenarioError(f"two files define scenario '{path.stem}': {files[path.stem].name} and {path.name}", file=folder)
            files[path.stem] = path
    return files


def scenario_names(folder: Path | str | None = None) -> list[str]:
    """Names of the scenarios in the folder (file stems), sorted, without loading them."""
    return sorted(_scenario_files(scenarios_dir(folder)))


def load_scenario(name: str, folder: Path | str | None = None) -> Scenario:
    """The scenario called `name`; `UnknownScenario` (with "Did you mean ...?") when there is no such file."""
    directory = scenarios_dir(folder)
    files = _scenario_files(directory)
    if name not in files:
        raise UnknownScenario(unknown_name_message("scenario", name, sorted(files)), file=directory)
    return load_scenario_file(files[name])


def list_scenarios(folder: Path | str | None = None) -> list[Scenario]:
    """Every scenario in the folder, sorted by name; the first invalid file raises `ScenarioError`."""
    return [load_scenario_file(path) for _, path in sorted(_scenario_files(scenarios_dir(folder)).items())]


def load_scenario_file(path: Path | str) -> Scenario:
    """Read, validate and compile one scenario file (its standing rules are parsed here)."""
    path = Path(path)
    raw = _read(path)
    try:
        scenario = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise _explain(exc, raw, path) from None
    if scenario.name != path.stem:
        raise ScenarioError(f"the name '{scenario.name}' must match the file name '{path.stem}'", file=path, field="name")
    for rule in scenario.rules:
        try:
            scenario.parse(rule.stl)
        except StlSyntaxError as exc:
            raise ScenarioError(str(exc), file=path, rule=rule.name, field="stl") from None
    scenario.rule_formulas()
    return scenario


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read the file ({exc})", file=path) from None
    try:
        raw = json.loads(text) if path.suffix == ".json" else yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"not valid JSON: {exc.msg}", file=path, line=exc.lineno) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"not valid YAML: {problem}", file=path, line=mark.line + 1 if mark else None) from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"a scenario file holds a mapping (name, bounds, robot, regions, rules), got {type(raw).__name__}", file=path)
    return raw


def _explain(exc: ValidationError, raw: dict[str, Any], path: Path) -> ScenarioError:
    """The first validation error as a ScenarioError naming the region or rule and the field."""
    error = exc.errors()[0]
    problem = error.get("ctx", {}).get("error")
    if isinstance(problem, RegionProblem) and (problem.region or problem.rule or problem.field):
        return ScenarioError(problem.message, file=path, region=problem.region, rule=problem.rule, field=problem.field)
    loc = list(error["loc"])
    message = error["msg"].removeprefix("Value error, ")
    if error["type"] in ("literal_error", "string_pattern_mismatch", "float_parsing", "float_type"):
        message += f" (got {error['input']!r})"
    region = rule = None
    if len(loc) >= 2 and loc[0] in ("regions", "rules") and isinstance(loc[1], int):
        items = raw.get(loc[0]) or []
        item = items[loc[1]] if loc[1] < len(items) else None
        label = item.get("name") if isinstance(item, dict) and item.get("name") else f"#{loc[1] + 1}"
        region, rule = (label, None) if loc[0] == "regions" else (None, label)
        loc = loc[2:]
    field = ".".join(str(part) for part in loc) or None
    return ScenarioError(message, file=path, region=region, rule=rule, field=field)
