"""What a plan request must pass before any work and what a plan's result must pass to be kept: one set of
checks, so the API (before queueing), `t3 plan` (before planning) and the worker (before storing) refuse
the same requests with the same words.

    request = with_operator_defaults(request, settings)  # budgets it did not name, within the maxima
    admit(request, scenario, settings)                # raises Inadmissible (or the STL's StlSyntaxError)
    outcome = within_trajectory_cap(outcome, settings)

A request is inadmissible when a budget it names is over the operator's maximum, the start lies off the
map or inside a wall or an obstacle, the formula looks further ahead than the operator's horizon cap or
further than a trajectory the operator's sample cap can hold, or the formula's value cannot depend on the
robot (the constant `true`, a window holding no time step of the scenario): such a plan would be judged
on an infinite robustness, which verifies nothing.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import shapely

from app.contracts import PlanRefused
from app.core.config import Settings
from app.domain import PlanOutcome, PlanRequest, Pose
from app.scenarios import SOLID_KINDS, Scenario
from app.stl import (
    Always,
    BoolConst,
    Eventually,
    Formula,
    InRegion,
    Signal,
    StlError,
    Until,
    hold_to_horizon,
    horizon,
    robustness,
    robustness_signal,
)


class Inadmissible(PlanRefused):
    """A request refused before any work: `code` names the check, `field` the request member at fault,
    `extensions` the details a client can act on (the maximum, the setting, the column, ...)."""

    def __init__(self, message: str, *, code: str, title: str, field: str, **extensions: Any) -> None:
        super().__init__(message, status=422, code=code)
        self.title = title
        self.field = field
        self.extensions = extensions


def with_operator_defaults(request: PlanRequest, settings: Settings) -> PlanRequest:
    """`request` with each budget it did not name set to the smaller of its default and the operator's
    maximum: lowering a maximum below a default must not refuse the requests that name no budgets."""
    named = request.budgets.model_fields_set
    lowered = {
        budget: maximum
        for budget, (_, maximum) in _budget_maxima(settings).items()
        if budget not in named and getattr(request.budgets, budget) > maximum
    }
    if not lowered:
        return request
    return request.model_copy(update={"budgets": request.budgets.model_copy(update=lowered)})


def admit(request: PlanRequest, scenario: Scenario, settings: Settings) -> None:
    """Raise `Inadmissible` naming what is wrong with `request` on `scenario`, if anything; an `stl` that
    does not parse raises `app.stl.StlSyntaxError`."""
    _check_budgets(request, settings)
    start = request.start or scenario.robot.start
    _check_start(start, scenario)
    if request.stl is None or not request.stl.strip():
        return
    spec = scenario.spec(request.stl)
    _check_horizon(spec, scenario, settings)
    check_depends_on_robot(spec, request.stl, scenario, start)


def within_trajectory_cap(outcome: PlanOutcome, settings: Settings) -> PlanOutcome:
    """The outcome, or a failure naming the cap when its trajectory is larger than the operator allows.

    The horizon cap keeps most such trajectories from being planned at all; a slow plan's trajectory
    can still outgrow the sample cap, so a result is checked again before it is kept."""
    samples = len(outcome.trajectory or ())
    cap = settings.max_trajectory_samples
    if samples <= cap:
        return outcome
    return outcome.model_copy(
        update=dict(
            status="failed",
            reason=f"the trajectory has {samples} samples, more than this service stores "
            f"({cap}, T3_MAX_TRAJECTORY_SAMPLES); shorten the formula's time bounds",
            trajectory=None,
            rho=None,
        )
    )


def _budget_maxima(settings: Settings) -> dict[str, tuple[str, float]]:
    """Each budget with an operator maximum: the setting's name and its value."""
    return {
        "translation_tries": ("max_stage_tries", settings.max_stage_tries),
        "task_tries": ("max_stage_tries", settings.max_stage_tries),
        "time_tries": ("max_stage_tries", settings.max_stage_tries),
        "controller_tries": ("max_stage_tries", settings.max_stage_tries),
        "restarts": ("max_restarts", settings.max_restarts),
        "max_llm_calls": ("max_llm_calls", settings.max_llm_calls),
        "deadline_s": ("max_deadline_s", settings.max_deadline_s),
    }


def _check_budgets(request: PlanRequest, settings: Settings) -> None:
    budgets = request.budgets
    for budget, (setting, maximum) in _budget_maxima(settings).items():
        asked = getattr(budgets, budget)
        if asked > maximum:
            raise Inadmissible(
                f"budgets.{budget} = {asked:g} is more than this service allows ({maximum:g}, set by the "
                f"operator as T3_{setting.upper()}).",
                code="budget-over-maximum", title="Budget over the operator's maximum", field=f"budgets.{budget}",
                maximum=maximum, setting=f"T3_{setting.upper()}",
            )


def _check_start(start: Pose, scenario: Scenario) -> None:
    bounds = scenario.bounds
    if not (bounds.x_min <= start.x <= bounds.x_max and bounds.y_min <= start.y <= bounds.y_max):
        raise Inadmissible(
            f"The start ({start.x:g}, {start.y:g}) lies outside the map bounds of scenario {scenario.name!r}: "
            f"x in [{bounds.x_min:g}, {bounds.x_max:g}], y in [{bounds.y_min:g}, {bounds.y_max:g}].",
            code="start-outside-bounds", title="Start outside the map", field="start", bounds=bounds.as_dict(),
        )
    point = shapely.Point(start.x, start.y)
    for region in scenario.regions:
        if region.kind in SOLID_KINDS and region.geometry.contains(point):
            raise Inadmissible(
                f"The start ({start.x:g}, {start.y:g}) lies inside the {region.kind} {region.name!r} "
                f"{region.shape.to_text()} of scenario {scenario.name!r}: no robot can start there; "
                "choose a start outside every wall and obstacle.",
                code="start-inside-obstacle", title="Start inside a wall or an obstacle", field="start",
                region=region.name, region_kind=region.kind,
            )


def _check_horizon(spec: Formula, scenario: Scenario, settings: Settings) -> None:
    """A plan is judged on the robot held to the spec's horizon: one longer than the operator's cap would
    make trajectories (and plan documents) too long to verify or store. A trajectory has a sample every
    dt from 0 to at least the horizon, so one the sample cap cannot hold is known before planning."""
    looks = horizon(spec)
    if looks > settings.max_horizon_s:
        raise Inadmissible(
            f"The STL formula looks {looks:g} s ahead, more than this service plans for ({settings.max_horizon_s:g} s, "
            "set by the operator as T3_MAX_HORIZON_S): shorten its time windows.",
            code="horizon-too-long", title="Specification horizon too long", field="stl",
            horizon_s=looks if math.isfinite(looks) else None,
        )
    dt = float(scenario.robot.dt)
    fewest = math.ceil(looks / dt - 1e-9) + 1
    cap = settings.max_trajectory_samples
    if fewest > cap:
        raise Inadmissible(
            f"The STL formula looks {looks:g} s ahead: at the robot's time step of {dt:g} s its trajectory has at "
            f"least {fewest} samples, more than this service stores ({cap}, set by the operator as "
            "T3_MAX_TRAJECTORY_SAMPLES): shorten its time windows.",
            code="trajectory-too-long", title="Trajectory longer than the service stores", field="stl",
            horizon_s=looks, samples=fewest, maximum=cap, setting="T3_MAX_TRAJECTORY_SAMPLES",
        )


def check_depends_on_robot(spec: Formula, text: str, scenario: Scenario, start: Pose) -> None:
    """Refuse `spec` (the formula `text` with the scenario's standing rules) when its robustness is infinite
    on the robot standing at `start`, on the scenario's time step: predicates are finite wherever the robot
    is, so an infinite value comes from the formula's shape (a constant, a window between two time steps)
    and is the same for every trajectory. The cascade runs this on a translated formula too."""
    dt = float(scenario.robot.dt)
    standing = Signal.from_samples([0.0, dt], [start.x, start.x], [start.y, start.y])
    try:
        held = hold_to_horizon(spec, standing)
        rho = float(robustness(spec, held))
    except StlError:  # a signal the trajectory lacks, say: the verifier names it on the first attempt
        return
    if math.isfinite(rho):
        return
    instruction = scenario.parse(text)
    culprit = _source_of_infinity(spec, held)
    written = _written(instruction, text, culprit)
    holds = rho > 0
    outcome = (
        "the formula holds whatever the robot does (it asks nothing of the robot)" if holds
        else "the formula fails whatever the robot does (no robot can satisfy it)"
    )
    if isinstance(culprit, BoolConst) and culprit == instruction:
        detail = f"The formula is constant `{_keyword(culprit)}`: " + (
            "it asks nothing of the robot." if holds else "no robot can satisfy it."
        )
    elif isinstance(culprit, BoolConst):
        detail = f"{_named(culprit, written)} fixes the formula's value: {outcome}."
    elif isinstance(culprit, (Always, Eventually, Until)):
        detail = (
            f"{_named(culprit, written)} contains no time step of the scenario (dt {dt:g} s): its value cannot "
            f"depend on the robot, so {outcome}."
        )
    else:
        detail = f"{_named(culprit, written)} has the same value for every trajectory, so {outcome}."
    raise Inadmissible(
        detail, code="stl-independent-of-robot", title="Specification independent of the robot", field="stl",
        **({"column": written[0]} if written else {}),
    )


def _source_of_infinity(node: Formula, held: Signal) -> Formula:
    """The sub-formula an infinite value comes from: the first child with an infinite value, followed
    down to a node whose children are all finite (a constant, or a window with no sample in it)."""
    for child in node.children:
        if np.isinf(robustness_signal(child, held)).any():
            return _source_of_infinity(child, held)
    return node


_KEYWORD = re.compile(r"\b(true|false|always|eventually|until)\b(\s*\[[^\]]*\])?")
_KEYWORD_OF = {True: "true", False: "false", Always: "always", Eventually: "eventually", Until: "until"}


def _written(instruction: Formula, text: str, culprit: Formula) -> tuple[int, str] | None:
    """(column, text) where `culprit` is written in the instruction's `text`; None when it is not there
    (it is part of a standing rule) or the text cannot be matched to the formula."""
    nodes = list(_keyword_nodes(instruction))
    matches = list(_KEYWORD.finditer(text))
    if len(nodes) != len(matches) or any(_keyword(node) != match[1] for node, match in zip(nodes, matches)):
        return None
    for node, match in zip(nodes, matches):
        if node == culprit:
            return match.start() + 1, re.sub(r"\s+", "", match[0])
    return None


def _keyword_nodes(node: Formula) -> Iterator[Formula]:
    """The nodes written as a keyword (constants, temporal operators), in the order the text has them."""
    if isinstance(node, InRegion):
        return
    if isinstance(node, Until):
        yield from _keyword_nodes(node.left)
        yield node
        yield from _keyword_nodes(node.right)
        return
    if isinstance(node, (BoolConst, Always, Eventually)):
        yield node
    for child in node.children:
        yield from _keyword_nodes(child)


def _keyword(node: Formula) -> str:
    return _KEYWORD_OF[node.value] if isinstance(node, BoolConst) else _KEYWORD_OF[type(node)]


def _named(culprit: Formula, written: tuple[int, str] | None) -> str:
    if written is None:
        return f"`{culprit}`"
    column, text = written
    return f"`{text}` (column {column})"
