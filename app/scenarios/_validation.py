"""Checking a scenario document a user sends: `POST`/`PUT /scenarios`, `t3 scenarios validate` and
`t3 plan --scenario-file` run exactly these checks, so a refusal reads the same everywhere.

    limits = ScenarioLimits.from_settings(settings)
    scenario = read_document(body, media="yaml", limits=limits, reserved=builtin_names)  # or ScenarioInvalid

Every refusal is a `ScenarioInvalid` naming the field path (`regions[2].polygon`, `rules[0].stl`,
`robot.start`), what is wrong, and a `code` (the API's problem type). The operator caps are checked on the
raw document before any geometry is built, so an oversized document costs no more than reading it.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Literal, get_args

import shapely
import yaml
from pydantic import ValidationError

from app.core.config import Settings
from app.scenarios._errors import ScenarioError
from app.scenarios._scenario import Scenario
from app.scenarios._schema import SOLID_KINDS, RegionKind, RegionProblem, format_number
from app.stl import Formula, InRegion, StlSyntaxError, horizon



class ScenarioInvalid(ScenarioError):
    """A scenario document refused: `path` names the field (`regions[2].kind`), `code` the problem type,
    `setting` the operator cap it is over (if any), `column` where in a rule's STL the error is."""

    def __init__(
        self, message: str, *, path: str | None, code: str, setting: str | None = None, column: int | None = None
    ) -> None:
        self.path = path
        self.code = code
        self.setting = setting
        self.column = column
        super().__init__(message, field=path)

    def _text(self) -> str:
        return f"{self.path}: {self.message}" if self.path else self.message


@dataclass(frozen=True)
class ScenarioLimits:
    """The operator's caps on a user's scenario (the `T3_MAX_*` settings named in each refusal)."""

    max_document_bytes: int
    max_regions: int
    max_rules: int
    max_polygon_vertices: int
    max_map_size_m: float
    max_robot_v_max: float
    max_robot_w_max: float
    min_robot_dt: float
    max_horizon_s: float

    @classmethod
    def from_settings(cls, settings: Settings) -> ScenarioLimits:
        return cls(
            max_document_bytes=settings.max_scenario_bytes,
            max_regions=settings.max_scenario_regions,
            max_rules=settings.max_scenario_rules,
            max_polygon_vertices=settings.max_polygon_vertices,
            max_map_size_m=settings.max_map_size_m,
            max_robot_v_max=settings.max_robot_v_max,
            max_robot_w_max=settings.max_robot_w_max,
            min_robot_dt=settings.min_robot_dt,
            max_horizon_s=settings.max_horizon_s,
        )


Media = Literal["yaml", "json"]


def read_document(
    data: bytes, *, media: Media, limits: ScenarioLimits, reserved: Iterable[str] = ()
) -> Scenario:
    """The scenario `data` (YAML or JSON text) describes, checked; `ScenarioInvalid` says what is wrong."""
    if len(data) > limits.max_document_bytes:
        raise _too_large(len(data), limits)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioInvalid(f"the document is not UTF-8 text (byte {exc.start})", path=None, code="not-a-document") from None
    return validate_document(_parse(text, media), limits=limits, reserved=reserved)


def _too_large(size: int, limits: ScenarioLimits) -> ScenarioInvalid:
    return ScenarioInvalid(
        f"the document is {size} bytes, more than this service accepts ({limits.max_document_bytes}, "
        "set by the operator as T3_MAX_SCENARIO_BYTES)",
        path=None, code="scenario-over-limit", setting="T3_MAX_SCENARIO_BYTES",
    )


def read_document_file(
    path: Path, *, limits: ScenarioLimits, reserved: Iterable[str] = ()
) -> Scenario:
    """`read_document` on a file: JSON for a `.json` file, YAML otherwise; reads no more than the size cap
    allows, so a huge file is refused without being read whole."""
    try:
        with open(path, "rb") as file:
            data = file.read(limits.max_document_bytes + 1)
            if len(data) > limits.max_document_bytes:
                raise _too_large(os.fstat(file.fileno()).st_size, limits)
    except OSError as exc:
        raise ScenarioInvalid(f"cannot read the file ({exc.strerror or exc})", path=None, code="not-a-document") from None
    return read_document(data, media=media_of(path), limits=limits, reserved=reserved)


def media_of(path: Path) -> Media:
    """How a scenario file is written, by its suffix: `.json` is JSON, anything else YAML."""
    return "json" if path.suffix.lower() == ".json" else "yaml"


def validate_document(raw: Any, *, limits: ScenarioLimits, reserved: Iterable[str] = ()) -> Scenario:
    """The scenario the parsed document `raw` describes, checked against the schema, the operator's
    `limits` and the map's own sense (rules over its regions, a free start, a key for every door);
    `reserved` are names it may not take (the built-in scenarios')."""
    if not isinstance(raw, dict):
        raise ScenarioInvalid(
            f"a scenario is a mapping (name, title, bounds, robot, regions, rules), got {_type_name(raw)}",
            path=None, code="scenario-invalid",
        )
    _check_caps(raw, limits)
    try:
        scenario = Scenario.model_validate(raw)
    except ValidationError as exc:
        raise _explain(exc, raw) from None
    if scenario.name in set(reserved):
        raise ScenarioInvalid(
            f"'{scenario.name}' is the name of a built-in scenario; choose another name",
            path="name", code="scenario-name-taken",
        )
    _check_map_size(scenario, limits)
    _check_robot(scenario, limits)
    mentioned = _check_rules(scenario, limits)
    _check_start(scenario)
    _check_doors(scenario, mentioned)
    return scenario


def canonical_document(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a JSON-ready document with every default filled in: what is stored and hashed."""
    return scenario.model_dump(mode="json", exclude_none=True)


def content_hash(document: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of a scenario document (sorted keys, no spaces)."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


# --- reading -----------------------------------------------------------------------------------------


# libyaml's loader when PyYAML has it (about 20 times faster than the pure-Python one).
_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _refuse_aliases(text: str) -> None:
    """Safe YAML without aliases: an alias repeats a subtree without its bytes, so a small document could
    expand past every cap (the "billion laughs"). Its events are read first, before anything is built."""
    for event in yaml.parse(text, Loader=_SafeLoader):
        if isinstance(event, yaml.AliasEvent):
            raise yaml.MarkedYAMLError(
                problem="aliases (*name) are not accepted in a scenario",
                problem_mark=event.start_mark,  # type: ignore[arg-type]  # libyaml's Mark has the same fields
            )


def _parse(text: str, media: Media) -> Any:
    try:
        return _parse_text(text, media)
    except RecursionError:  # both parsers recurse per level of nesting; a scenario is a few levels deep
        raise ScenarioInvalid(
            f"not valid {media.upper()}: nested too deeply for a scenario", path=None, code="not-a-document"
        ) from None


def _parse_text(text: str, media: Media) -> Any:
    if media == "json":
        try:
            return json.loads(text, parse_constant=_refuse_constant)
        except json.JSONDecodeError as exc:
            raise ScenarioInvalid(
                f"not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})", path=None, code="not-a-document"
            ) from None
        except ValueError as exc:
            raise ScenarioInvalid(f"not valid JSON: {exc}", path=None, code="not-a-document") from None
    try:
        _refuse_aliases(text)
        return yaml.load(text, Loader=_SafeLoader)  # a SafeLoader, aliases refused above
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise ScenarioInvalid(f"not valid YAML: {problem}{where}", path=None, code="not-a-document") from None


def _refuse_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number a scenario may hold")


# --- the checks --------------------------------------------------------------------------------------


def _check_caps(raw: dict[str, Any], limits: ScenarioLimits) -> None:
    regions = raw.get("regions")
    if isinstance(regions, list):
        _over_cap(len(regions), limits.max_regions, "regions", "regions", "T3_MAX_SCENARIO_REGIONS")
        for index, region in enumerate(regions):
            polygon = region.get("polygon") if isinstance(region, dict) else None
            if isinstance(polygon, list):
                _over_cap(
                    len(polygon), limits.max_polygon_vertices, "vertices", f"regions[{index}].polygon",
                    "T3_MAX_POLYGON_VERTICES",
                )
    rules = raw.get("rules")
    if isinstance(rules, list):
        _over_cap(len(rules), limits.max_rules, "rules", "rules", "T3_MAX_SCENARIO_RULES")


def _over_cap(count: int, cap: int, things: str, path: str, setting: str) -> None:
    if count > cap:
        raise ScenarioInvalid(
            f"{count} {things}, more than this service accepts ({cap}, set by the operator as {setting})",
            path=path, code="scenario-over-limit", setting=setting,
        )


def _check_map_size(scenario: Scenario, limits: ScenarioLimits) -> None:
    bounds = scenario.bounds
    side = max(bounds.x_max - bounds.x_min, bounds.y_max - bounds.y_min)
    if side > limits.max_map_size_m:
        raise ScenarioInvalid(
            f"the map bounds {bounds.to_text()} have a side of {format_number(side)} m, longer than this service "
            f"accepts ({format_number(limits.max_map_size_m)} m, set by the operator as T3_MAX_MAP_SIZE_M)",
            path="bounds", code="scenario-over-limit", setting="T3_MAX_MAP_SIZE_M",
        )


def _check_robot(scenario: Scenario, limits: ScenarioLimits) -> None:
    robot = scenario.robot
    checks = (
        ("v_max", robot.v_max > limits.max_robot_v_max, "more", "m/s", limits.max_robot_v_max, "T3_MAX_ROBOT_V_MAX"),
        ("w_max", robot.w_max > limits.max_robot_w_max, "more", "rad/s", limits.max_robot_w_max, "T3_MAX_ROBOT_W_MAX"),
        ("dt", robot.dt < limits.min_robot_dt, "less", "s", limits.min_robot_dt, "T3_MIN_ROBOT_DT"),
    )
    for field, refused, than, unit, bound, setting in checks:
        if refused:
            raise ScenarioInvalid(
                f"{field} = {format_number(getattr(robot, field))} {unit} is {than} than this service plans for "
                f"({format_number(bound)} {unit}, set by the operator as {setting})",
                path=f"robot.{field}", code="robot-limit-out-of-bounds", setting=setting,
            )


def _check_rules(scenario: Scenario, limits: ScenarioLimits) -> dict[str, set[str]]:
    """Parse every standing rule over the regions; the region names each one mentions, by rule name. A rule
    looking further ahead than plans may (`T3_MAX_HORIZON_S`) would have every plan on the map refused."""
    mentioned: dict[str, set[str]] = {}
    for index, rule in enumerate(scenario.rules):
        try:
            formula = scenario.parse(rule.stl)
        except StlSyntaxError as exc:
            unknown = exc.message.startswith("unknown region")
            raise ScenarioInvalid(
                f"the rule '{rule.name}' does not parse: {exc.message} (column {exc.column})",
                path=f"rules[{index}].stl", code="rule-unknown-region" if unknown else "rule-syntax-error",
                column=exc.column,
            ) from None
        looks = horizon(formula)
        if looks > limits.max_horizon_s:
            raise ScenarioInvalid(
                f"the rule '{rule.name}' looks {format_number(looks)} s ahead, more than this service plans for "
                f"({format_number(limits.max_horizon_s)} s, set by the operator as T3_MAX_HORIZON_S): every plan "
                "on this map would be refused",
                path=f"rules[{index}].stl", code="scenario-over-limit", setting="T3_MAX_HORIZON_S",
            )
        mentioned[rule.name] = set(_region_names(formula))
    return mentioned


def _region_names(formula: Formula) -> Iterable[str]:
    if isinstance(formula, InRegion):
        yield formula.name
        return
    for child in formula.children:
        yield from _region_names(child)


def _check_start(scenario: Scenario) -> None:
    start = scenario.robot.start
    point = shapely.Point(start.x, start.y)
    for index, region in enumerate(scenario.regions):
        if region.kind in SOLID_KINDS and region.geometry.contains(point):
            raise ScenarioInvalid(
                f"the start ({format_number(start.x)}, {format_number(start.y)}) lies inside the {region.kind} "
                f"'{region.name}' (regions[{index}]); no plan could leave it",
                path="robot.start", code="start-blocked",
            )


def _check_doors(scenario: Scenario, mentioned: dict[str, set[str]]) -> None:
    """A door is a passage the robot may cross only after a key: some standing rule must name the door
    and a region of kind `key` (as `((not in(door)) until in(key)) or always(not in(door))` does)."""
    keys = {region.name for region in scenario.regions if region.kind == "key"}
    for index, region in enumerate(scenario.regions):
        if region.kind != "door":
            continue
        if any(region.name in names and names & keys for names in mentioned.values()):
            continue
        example = f"((not in({region.name})) until in(KEY)) or always (not in({region.name}))"
        lack = "the map has no region of kind key" if not keys else "no standing rule names it together with a key"
        raise ScenarioInvalid(
            f"the door '{region.name}' has no key: {lack}; add a key region and a rule such as {example}, "
            "or make the passage a room",
            path=f"regions[{index}]", code="door-without-key",
        )


# --- schema errors as paths -------------------------------------------------------------------------

_KINDS = ", ".join(get_args(RegionKind))


def _explain(exc: ValidationError, raw: dict[str, Any]) -> ScenarioInvalid:
    """The first schema error as a ScenarioInvalid with the field path of the raw document."""
    error = exc.errors()[0]
    problem = error.get("ctx", {}).get("error")
    loc = list(error["loc"])
    if isinstance(problem, RegionProblem):
        return ScenarioInvalid(problem.message, path=_problem_path(problem, loc, raw), code=problem.code)
    message = error["msg"].removeprefix("Value error, ")
    code = "scenario-invalid"
    if error["type"] == "literal_error" and loc[-1:] == ["kind"] and loc[:1] == ["regions"]:
        message = f"unknown kind {error['input']!r}; a region's kind is one of {_KINDS}"
        code = "unknown-region-kind"
    elif error["type"] in ("literal_error", "string_pattern_mismatch", "float_parsing", "float_type"):
        message += f" (got {error['input']!r})"
    return ScenarioInvalid(message, path=_path(loc) or None, code=code)


def _problem_path(problem: RegionProblem, loc: list[Any], raw: dict[str, Any]) -> str | None:
    """Where a `RegionProblem` points: its region or rule (found by name in the raw list; a duplicate
    name points at its second use) and field, or the error's own location."""
    for listed, name in (("regions", problem.region), ("rules", problem.rule)):
        if name is None:
            continue
        items = raw.get(listed) or []
        indexes = [i for i, item in enumerate(items) if isinstance(item, dict) and item.get("name") == name]
        if indexes:
            index = indexes[1] if problem.code == "duplicate-name" and len(indexes) > 1 else indexes[0]
            return _path([listed, index, *(problem.field.split(".") if problem.field else [])])
    parts = [*loc, *(problem.field.split(".") if problem.field else [])]
    return _path(parts) or None


def _path(parts: list[Any]) -> str:
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def _type_name(value: Any) -> str:
    return {list: "a list", str: "a string", type(None): "an empty document"}.get(type(value), type(value).__name__)
