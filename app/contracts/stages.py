"""The stage contracts: the interfaces the cascade drives and the values that cross them.

This floor sits below the cascade (which orchestrates) and the stages (which implement): `app.cascade`
has the LLM planners, `app.solver` the LLM-free ones, `app.controller` the trajectory stage.

A planner *proposes*; the cascade *verifies* and records. So a `TaskPlanner` or `TimePlanner` (the LLM
planners here, the solver in `app.solver`) returns a `Proposal` and never judges its own output: the
cascade runs logical or temporal verification on it, turns the proposal into an `Attempt` and emits it.
The `TrajectoryStage` (in `app.controller`) is the exception: it verifies its own controllers and final
trajectory and emits its own `controller` / `trajectory` attempts through `context.sink`.

Waypoint convention: planners return the subgoals *after* the start. The verified path is
`[context.start] + waypoints`; a timed path starts at `(start, t=0)`. A planner may repeat the start as
its first waypoint (the cascade then drops the duplicate).
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, Literal, Protocol, TypeVar

from app.contracts.attempts import AttemptRecorder
from app.domain import Backend, Budgets, ControllerSource, KinematicFlags, LlmCallRecord, Pose, TimedWaypoint, TrajectorySample, Waypoint
from app.llm import LlmClient, LlmSettings
from app.scenarios import Scenario
from app.stl import Formula

Output = TypeVar("Output")

FeedbackStage = Literal["translation", "task", "time", "trajectory"]


class PlanRefused(Exception):
    """A request this process cannot run as asked (no LLM configured, unknown backend, no STL for the solver).

    Raised before any work; the API answers it as a problem (`status`, `code`), the CLI as exit code 2.
    """

    def __init__(self, message: str, *, status: int = 422, code: str = "plan-refused", stage: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.status = status
        self.code = code
        self.stage = stage


class BudgetExhausted(Exception):
    """A stage cannot go on: the plan's LLM call budget is spent (raise it instead of calling the LLM).

    Not a crash: the cascade ends that stage (a fallback backend may take over) with this message as
    the reason.
    """


@dataclass(frozen=True)
class Feedback:
    """Why an earlier output was refused, in words a planner can act on.

    `output` is the refused output in the JSON form of `Attempt.parsed` (None for a parse failure);
    `explanation` is the verifier's text (which clause, where, by how much) or the parse error.
    `reply` is the receiving planner's own reply that led to it (its assistant turn on the retry), None
    when there was none (a solver, a provider failure).
    """

    stage: FeedbackStage
    output: Any
    explanation: str
    rho: float | None = None
    reply: str | None = None


@dataclass
class Proposal(Generic[Output]):
    """What one planner try produced, with everything the attempt record needs.

    `output` None means the try produced nothing usable; `parse_error` then says why (sent back as
    feedback). `give_up` tells the cascade that asking this planner again is pointless (a solver that
    proved the spec unsatisfiable or spent its budget); `parse_error` is then the plan's failure reason.
    """

    output: Output | None
    parse_error: str | None = None
    backend: str = "llm"
    model: str | None = None
    messages: list[dict[str, str]] = field(default_factory=list)
    raw_reply: str | None = None
    reasoning: str | None = None
    calls: list[LlmCallRecord] = field(default_factory=list)
    latency_s: float = 0.0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    solver_stats: dict[str, Any] | None = None
    give_up: bool = False


@dataclass
class TrajectoryResult:
    """The trajectory stage's verdict on one set of timed waypoints.

    `passed` only when a controller passed motional verification *and* its simulated trajectory
    satisfies `context.spec` (rho >= 0). `explanation` says which clauses the trajectory violates,
    `reason` why no trajectory could be judged (e.g. no controller passed). `kinematic_flags` are the
    simulator's clipping of the controller's requests: informative, never a verdict of their own (the
    trajectory is simulated with the clipped controls, so it is feasible by construction).
    """

    passed: bool
    trajectory: list[TrajectorySample] = field(default_factory=list)
    rho: float | None = None
    explanation: str | None = None
    reason: str | None = None
    kinematic_flags: KinematicFlags | None = None
    controller_source: ControllerSource | None = None  # which controller drove it: llm, cache or reference

    def describe(self) -> str | None:
        """The explanation (or reason), and the kinematic flags when the controls were clipped.

        On a failure this is what goes back to the task planner and into the plan's failure reason:
        clipped controls on a violated trajectory mean the controller could not keep to the timing.
        """
        text = self.explanation or self.reason
        flags = self.kinematic_flags
        if flags is None or not flags.any:
            return text
        note = f"kinematic flags: {flags.describe()}"
        if not self.passed and self.rho is not None:  # a judged trajectory that violates the spec
            note += (
                ". The controller asked for more than v_max / w_max allow and could not keep to these timed "
                "waypoints: allow more time for the legs and the turns"
            )
        return f"{text}\n{note}" if text else note


@dataclass(frozen=True)
class PlanContext:
    """Everything a stage may read about the plan it works on, as it stands when the stage is called.

    Frozen: the cascade makes a new one where the plan learns something (`dataclasses.replace`: after
    translation one with `stl` and `spec`, then one with `logical_spec`), and what a stage tells a later
    one travels as an argument of that stage's call, never through the context.

    `sink` numbers the attempts: a stage builds each `Attempt` with any `index` (0 is fine) and awaits
    `context.sink.record(attempt)`; the sink replaces the index with the next one of the plan and
    counts its `calls` against `budgets.max_llm_calls`. Check `llm_calls_left()` before an LLM call.
    """

    scenario: Scenario
    instruction: str | None
    stl: str | None
    spec: Formula | None  # the timed formula and every standing rule (None before translation)
    start: Pose
    budgets: Budgets
    sink: AttemptRecorder
    llm_client: LlmClient | None = None  # None when no LLM is configured
    llm_settings: LlmSettings | None = None
    model: str | None = None  # the request's model override
    deadline: float = float("inf")  # loop.time() by which the plan must end
    logical_spec: Formula | None = None  # the untimed formula logical verification checks (None before `spec`)

    def llm_calls_left(self) -> int:
        return max(0, self.budgets.max_llm_calls - self.sink.llm_calls)

    def time_left(self) -> float:
        return self.deadline - asyncio.get_running_loop().time()

    def require_spec(self) -> Formula:
        """`spec`, for the stages after the specification stage (which sets it): an error before."""
        if self.spec is None:
            raise AssertionError("the spec is read before the specification stage set it")
        return self.spec


class Translator(Protocol):
    """Natural language -> STL text in the scenario's vocabulary (the cascade parses it)."""

    async def translate(self, context: PlanContext, feedback: Sequence[Feedback]) -> Proposal[str]: ...


class TaskPlanner(Protocol):
    """Subgoal waypoints (after the start) for `context.spec`; `feedback` holds every refusal so far, oldest
    first, from logical verification, and from the time and trajectory stages on a re-plan."""

    async def plan_waypoints(
        self, context: PlanContext, feedback: Sequence[Feedback]
    ) -> Proposal[list[Waypoint]]: ...


class TimePlanner(Protocol):
    """One time per waypoint (seconds from the plan start, the start itself is t = 0) for `context.spec`
    within `context.scenario.robot.v_max`; `feedback` holds the temporal refusals of these waypoints."""

    async def plan_times(
        self, context: PlanContext, waypoints: Sequence[Waypoint], feedback: Sequence[Feedback]
    ) -> Proposal[list[TimedWaypoint]]: ...


class TrajectoryStage(Protocol):
    """Timed waypoints (verified, after the start) -> a verified trajectory. Emits its own attempts.

    `asks_llm_for_controller` is the policy of the planners that produced the waypoints
    (`Planners.asks_llm_for_controller`, chosen by the composition root). `controller_failures` says,
    oldest first, why this plan's earlier final trajectories failed where the controller was at fault (a
    timing the robot can follow, turns included, not tracked): the stage then asks for a better controller.
    """

    async def run(
        self, context: PlanContext, timed_waypoints: Sequence[TimedWaypoint], *, asks_llm_for_controller: bool,
        controller_failures: Sequence[str] = (),
    ) -> TrajectoryResult: ...


@dataclass(frozen=True)
class Planners:
    """The planners of one backend; `fallback` takes over when this one cannot go on.

    `translator` is None for a backend that plans only from STL. `asks_llm_for_controller`: whether the
    trajectory stage may ask an LLM for a controller while these planners run the plan (else it takes a
    cached or the reference controller). Built by the composition root (`app.composition.make_planners`),
    driven by the cascade.
    """

    name: Backend
    translator: Translator | None
    task: TaskPlanner
    time: TimePlanner
    fallback: Planners | None = None
    asks_llm_for_controller: bool = field(kw_only=True)
