"""The API's request and response bodies (`*Create` in, `*Public` out, `*sPublic` for pages)."""

from datetime import datetime
from typing import Any, Generic, TypeVar

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.domain import Budgets, PlanRequest, Pose
from app.resources import AttemptResource, PlanLinks, PlanResource
from app.scenarios import Box, ExampleFormula, Region, RobotModel, Rule

_PUBLIC = ConfigDict(ser_json_inf_nan="strings")
Item = TypeVar("Item")


# NaN and +-Infinity (JSON literals or strings) are refused in every number of a request: stored they
# become null, and nothing downstream can plan from them.
_FINITE = ConfigDict(allow_inf_nan=False)


class PoseCreate(Pose):
    """A start pose as a client sends it: finite numbers only."""

    model_config = _FINITE


class BudgetsCreate(Budgets):
    """Budgets as a client sends them: finite numbers only. A budget sent over the operator's maximum is
    refused at submission (422 `budget-over-maximum`); one left out takes its default, or the operator's
    maximum where that is lower."""

    model_config = _FINITE


class PlanCreate(PlanRequest):
    """A plan request: a scenario and an instruction and/or an STL formula over its regions."""

    start: PoseCreate | None = None
    budgets: BudgetsCreate = Field(default_factory=BudgetsCreate)

    @field_validator("scenario", "instruction", "stl", "model")
    @classmethod
    def _no_nul_character(cls, value: str | None) -> str | None:
        # PostgreSQL text cannot hold NUL; refused here on every database alike.
        if value is not None and "\x00" in value:
            raise ValueError(f"must not contain a NUL character (at index {value.index(chr(0))})")
        return value

    model_config = ConfigDict(
        extra="forbid",
        allow_inf_nan=False,
        json_schema_extra={
            "examples": [  # the first runs on a default set-up (no LLM: the solver backend); the second needs an LLM
                {"scenario": "household", "stl": "eventually[0,20](in(Kitchen)) and always(not in(LivingRoom))"},
                {"scenario": "household", "instruction": "Visit the Kitchen, then the Bedroom within 20 s."},
            ]
        },
    )


class PlanLinksPublic(PlanLinks):
    scenario: str = Field(description="the scenario at the version the plan was planned on")


class PlanPublic(PlanResource):
    """A plan as clients see it. The verified geometry is filled in by GET /plans/{id} only."""

    id: str
    links: PlanLinksPublic


class Page(BaseModel, Generic[Item]):
    """One page of a cursor-paginated list; pass `next_cursor` as `cursor` for the next page."""

    model_config = _PUBLIC

    data: list[Item]
    count: int = Field(description="items matching the query on all pages (not only this one)")
    next_cursor: str | None = Field(description="null on the last page")


class PlansPublic(Page[PlanPublic]):
    """One page of plans, newest first; pass `next_cursor` as `cursor` for the next page."""


class AttemptPublic(AttemptResource):
    """One try of one stage: what was sent, what came back, and the verifier's verdict."""

    id: int


class AttemptsPublic(Page[AttemptPublic]):
    """One page of a plan's attempts in order; pass `next_cursor` as `cursor` for the next page."""


class ScenarioPublic(BaseModel):
    """A scenario: map bounds, robot, regions (the names `in(Name)` may use) and standing rules."""

    name: str
    title: str
    description: str
    bounds: Box
    robot: RobotModel
    regions: list[Region]
    rules: list[Rule]
    environment: str = Field(description="the scenario as the planner prompts describe it")
    builtin: bool = Field(description="a built-in scenario (visible to every caller, not versioned)")
    version: int | None = Field(description="this version's number (null: a built-in)")
    latest_version: int | None = Field(description="the newest version's number (null: a built-in)")
    content_hash: str = Field(description="sha256 of the canonical scenario document; a plan records it")
    created_at: datetime | None = Field(description="when this version was made (null: a built-in)")
    archived: bool = Field(False, description="deleted by its owner: only its plans still read it, by version")
    examples: list[ExampleFormula] = Field(
        default_factory=list, description="formulas over this scenario's regions that plan as written (docs/formulas.md)"
    )


class ScenariosPublic(BaseModel):
    data: list[ScenarioPublic]
    count: int


class HealthPublic(BaseModel):
    status: str
    detail: dict[str, Any] = Field(default_factory=dict)
