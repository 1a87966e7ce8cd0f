"""Plain value types shared by the planners, the verifier adapters, the storage and the viewer.

Coordinates are metres in the scenario frame, headings radians, times seconds from the plan start.
"""

from datetime import datetime, timezone
from enum import StrEnum
from typing import Any, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field


class _Value(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Waypoint(_Value):
    """A subgoal position from the task planner (no time yet)."""

    x: float
    y: float


class TimedWaypoint(_Value):
    """A subgoal position with the time the robot should be there."""

    x: float
    y: float
    t: float


class Pose(_Value):
    """A unicycle's state: position and heading."""

    x: float
    y: float
    theta: float = 0.0


def step_time(step: int, dt: float) -> float:
    """The time of simulator step `step`: k * dt without float noise (3 * 0.1 is 0.30000000000000004)."""
    return round(step * dt, 9)


class TrajectorySample(_Value):
    """One simulator step: the state at time t and the (clipped) controls applied from t."""

    t: float
    x: float
    y: float
    theta: float
    v: float = 0.0
    w: float = 0.0


class KinematicFlags(_Value):
    """Control requests beyond the robot's limits during one simulation; the simulator clipped them.

    `steps` controls were simulated; `v_exceeded` / `w_exceeded` of them asked for |v| > v_max or
    |w| > w_max; `worst_v` / `worst_w` are the largest requested |v| / v_max and |w| / w_max (1.0 or
    less: the controller never asked for more than the robot can do). The simulated trajectory used
    the clipped controls, so it is feasible whatever the flags say: they tell how far the controller's
    intent was from what the robot did.
    """

    steps: int = 0
    v_exceeded: int = 0
    w_exceeded: int = 0
    worst_v: float = 0.0
    worst_w: float = 0.0

    @property
    def any(self) -> bool:
        return self.v_exceeded > 0 or self.w_exceeded > 0

    def describe(self) -> str:
        if not self.any:
            return "controls within limits"
        return (
            f"{self.v_exceeded}/{self.steps} steps asked for |v| > v_max (worst {self.worst_v:.2f} x v_max), "
            f"{self.w_exceeded}/{self.steps} asked for |w| > w_max (worst {self.worst_w:.2f} x w_max); clipped"
        )


# --- The records a plan leaves behind -------------------------------------------------------------

Stage = Literal["translation", "task", "time", "controller", "trajectory"]
Verdict = Literal["pass", "fail", "error"]
PlanStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class Backend(StrEnum):
    """The planners a plan runs on: the LLM's (translation, task, time, controller), the LLM-free solver's
    (from STL only), or the LLM's translation in front of the solver. The values are the wire names."""

    LLM = "llm"
    SOLVER = "solver"
    TRANSLATE_SOLVER = "translate+solver"


# The backends that may take over when a plan's own gives up (`PlanRequest.fallback` spells them).
FALLBACKS: tuple[Backend, ...] = (Backend.SOLVER,)

# JSON has no infinity; robustness can be +-inf (an `always` over an empty window). Such values are
# written as the strings "Infinity" / "-Infinity", which pydantic and Python's json both read back.
_RECORD_CONFIG = ConfigDict(extra="forbid", ser_json_inf_nan="strings")


class LlmCallRecord(BaseModel):
    """One HTTP request to an LLM endpoint (a retry is its own record). Never holds an API key."""

    model_config = _RECORD_CONFIG

    model: str
    latency_s: float
    prompt_tokens: int = 0
    completion_tokens: int = 0
    status_code: int | None = None
    error: str | None = None


Check = Literal["logical_relaxed", "logical_untimed", "temporal", "trajectory"]


class Attempt(BaseModel):
    """One try of one stage, emitted to an `AttemptSink` as soon as it is verified.

    `parsed` is JSON-able: waypoints `[[x, y], ...]`, timed waypoints `[[x, y, t], ...]`,
    `{"code": ...}` for a controller, trajectory samples for the final trajectory.
    `kinematic_flags`: on a `trajectory` attempt, the simulator's clipping of the controller's requests.
    """

    model_config = _RECORD_CONFIG

    stage: Stage
    index: int = Field(ge=0, description="0-based position in the plan's attempt history")
    backend: str = Field(description='"llm", "solver", "reference" or "cache"')
    model: str | None = None
    messages: list[dict[str, str]] = Field(default_factory=list)
    raw_reply: str | None = None
    reasoning: str | None = None
    parsed: Any = None
    parse_error: str | None = None
    verdict: Verdict
    rho: float | None = None
    explanation: str | None = None
    check: Check | None = Field(
        None,
        description="the STL check that judged this attempt: logical_relaxed or logical_untimed (waypoints), "
        "temporal (timed waypoints), trajectory (the final trajectory); null for translation and controller tries",
    )
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    calls: list[LlmCallRecord] = Field(default_factory=list)
    solver_stats: dict[str, Any] | None = None
    kinematic_flags: KinematicFlags | None = None
    started_at: datetime = Field(default_factory=lambda: datetime.now(timezone.utc))

    @property
    def llm_calls(self) -> int:
        return len(self.calls)


class AttemptSink(Protocol):
    """Where the cascade sends every attempt as it happens (memory in tests, the database in workers), the
    moment each stage starts (so a client sees the stage running before its first attempt ends), and how a
    long stage is getting on while it works."""

    async def record(self, attempt: Attempt) -> None: ...

    async def stage_started(self, stage: Stage) -> None: ...

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        """The state of `stage` now, sent often while it works; a sink may keep only some of the reports.

        `data["phase"]` says what the stage is doing: `search` or `tracking` (the solver: `effort_used`,
        `effort_budget`, `best_rho` so far; `tracking` while the reference controller follows a candidate)
        or `waiting` (an LLM request: `try`, the stage's attempt it will be, `waiting_s`, and `tokens`, those of
        the reply streamed so far).
        """


# The operator's ceiling on what one request may ask of the LLM-free solver (effort units: plan
# evaluations, paths planned, tracking checks; see docs/solver.md) and on its wall-clock safety cap.
SOLVER_MAX_EFFORT = 2_000_000
SOLVER_MAX_WALL_S = 600.0


class Budgets(BaseModel):
    """Per-request limits; every loop of the cascade is bounded by one of these."""

    model_config = ConfigDict(extra="forbid")

    translation_tries: int = Field(3, ge=1, le=20)
    task_tries: int = Field(3, ge=1, le=20)
    time_tries: int = Field(3, ge=1, le=20)
    controller_tries: int = Field(3, ge=1, le=20)
    restarts: int = Field(2, ge=0, le=10, description="times the cascade may restart at the task planner")
    max_llm_calls: int = Field(40, ge=1, le=500)
    deadline_s: float = Field(600.0, gt=0, le=86_400)
    solver_effort: int | None = Field(
        None, ge=1, le=SOLVER_MAX_EFFORT,
        description="effort units per solver search (None: the solver's default); the same effort gives the same answer on any machine load",
    )
    solver_wall_s: float | None = Field(
        None, gt=0, le=SOLVER_MAX_WALL_S, description="a deadline per solver search, seconds (None: none; the effort alone decides, within deadline_s)"
    )


class PlanRequest(BaseModel):
    """What a client asks for. `stl` given: no translation. `backend` None: chosen by configuration."""

    model_config = ConfigDict(extra="forbid")

    scenario: str = Field(min_length=1, max_length=100)
    instruction: str | None = Field(None, max_length=4000)
    stl: str | None = Field(None, max_length=8000)
    start: Pose | None = None
    budgets: Budgets = Field(default_factory=Budgets)
    backend: Backend | None = None
    fallback: Literal["solver"] | None = None
    model: str | None = Field(None, max_length=200)


# Which controller drove a plan's final trajectory: one the LLM wrote for this plan, one verified earlier
# and taken from the cache, or the bundled reference controller (the fallback).
ControllerSource = Literal["llm", "cache", "reference"]


class PlanOutcome(BaseModel):
    """How a plan ended. A success always carries a trajectory whose final rho is >= 0.

    `best_attempt` is the index of the attempt `reason`, `rho` and `explanation` refer to: on a failure
    the best attempt (furthest stage, then highest rho), on a success the final trajectory's attempt;
    None when no attempt was made (a refused request).
    """

    model_config = _RECORD_CONFIG

    status: Literal["succeeded", "failed", "cancelled"]
    reason: str | None = None
    stl: str | None = None
    waypoints: list[Waypoint] | None = None
    timed_waypoints: list[TimedWaypoint] | None = None
    trajectory: list[TrajectorySample] | None = None
    rho: float | None = None
    explanation: str | None = None
    best_attempt: int | None = Field(None, ge=0)
    controller_source: ControllerSource | None = None
    attempts: int = 0
    llm_calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
