"""The metrics of an evaluation, as the T3 paper defines them, plus the costs and failure causes.

- Success rate: the share of instructions whose plan succeeded, i.e. whose final trajectory satisfies
  every spatial, temporal and kinematic constraint (status `succeeded`, final rho >= 0).
- Average LLM calls per instruction: every HTTP request to an LLM (retries included) over all rows.
- Average time per LLM call: the mean latency of those requests.
- Success rate without reference fallbacks: a success whose plan asked an LLM for a controller, got none
  that passed motional verification and so ran its final trajectory on the bundled reference controller
  counts as a failure: what the LLM achieved alone. Only plans that asked an LLM for a controller can fall
  back: on the solver backends the reference controller (or a cached one) is the design, not a fallback,
  and the rate is None for a group in which no plan asked.
- Success rate on the satisfiable rows: successes over the rows left once the rows the solver proved
  unsatisfiable and the rows whose STL does not parse are set aside (both are counted apart, not as misses).
Beside them: calls and first-try success per stage, tokens, wall time per plan and why plans failed,
overall and broken down by difficulty, by scenario and by spec family (for rows that name one).

Each plan is measured on the attempts of its final run: a run interrupted by a stopped worker is re-run
from the start, and its attempts (kept in the database) are counted apart as `discarded_attempts`.
"""

import math
import statistics
from collections import Counter
from collections.abc import Iterable, Sequence

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.domain import Attempt

STAGES = ("translation", "task", "time", "controller", "trajectory")

_CONFIG = ConfigDict(extra="forbid", ser_json_inf_nan="strings")


class _PlanOutcome(BaseModel):
    """Which row a plan ran and how it ended: what a record and a report row share."""

    model_config = _CONFIG

    row_id: str
    scenario: str
    difficulty: str
    family: str | None = Field(None, description="the row's spec family, when its dataset names one")
    plan_id: str
    status: str
    rho: float | None = None


class PlanRecord(_PlanOutcome):
    """One evaluated row: its plan's outcome and the attempts of the plan's final run."""

    reason: str | None = None
    attempts: list[Attempt] = Field(default_factory=list)
    wall_s: float | None = Field(None, description="claim of the final run to the plan's finish")
    runs: int = Field(1, description="times a worker claimed the plan")
    discarded_attempts: int = Field(0, description="attempts of earlier, interrupted runs")


class StageMetrics(BaseModel):
    model_config = _CONFIG

    plans_reaching: int = Field(description="plans with at least one attempt of this stage")
    attempts: int
    passed: int
    llm_calls: int
    avg_llm_calls: float | None = Field(description="LLM calls of this stage per plan reaching it")
    first_try_passed: int = Field(description="plans whose first attempt of this stage passed")
    first_try_rate: float | None


class GroupMetrics(BaseModel):
    model_config = _CONFIG

    rows: int
    succeeded: int
    success_rate: float | None
    clean_successes: int = Field(description="succeeded with no refused attempt at any stage")
    reference_successes: int = Field(
        0, description="succeeded on the bundled reference controller, as a fallback or because no LLM was asked"
    )
    llm_controller_plans: int = Field(0, description="plans whose final run asked an LLM for a controller")
    reference_fallbacks: int = Field(
        0, description="succeeded on the bundled reference controller after the LLM was asked for a controller "
        "and none passed motional verification"
    )
    success_rate_without_fallbacks: float | None = Field(
        None, description="success rate counting a reference fallback as a failure; None when no plan asked an "
        "LLM for a controller"
    )
    proved_unsatisfiable: int = Field(
        0, description="rows that did not succeed because the solver proved their spec unsatisfiable"
    )
    unparseable: int = Field(0, description="rows whose STL formula does not parse (failed before any attempt)")
    success_rate_satisfiable: float | None = Field(
        None, description="succeeded / (rows - proved_unsatisfiable - unparseable); None when no such row is left"
    )
    avg_llm_calls: float | None = Field(description="LLM calls per instruction")
    avg_time_per_call_s: float | None = Field(description="mean latency of one LLM call (None: no calls)")
    llm_calls: int
    prompt_tokens: int
    completion_tokens: int
    avg_tokens: float | None = Field(description="prompt + completion tokens per instruction")
    avg_attempts: float | None
    avg_wall_s: float | None
    median_wall_s: float | None
    p90_wall_s: float | None

    @model_validator(mode="before")
    @classmethod
    def _retired_rate_dropped(cls, data):
        """A report written before the fallbacks were told apart carries `success_rate_without_reference`,
        which counted every success on the reference controller as a fallback, even where no LLM was asked
        for a controller: it loads without that rate."""
        if isinstance(data, dict) and "success_rate_without_reference" in data:
            return {key: value for key, value in data.items() if key != "success_rate_without_reference"}
        return data


class PlanRow(_PlanOutcome):
    """One row of the report's per-plan table."""

    attempts: int
    llm_calls: int
    prompt_tokens: int
    completion_tokens: int
    wall_s: float | None
    runs: int
    failure_cause: str | None
    reason: str | None = Field(description="the plan's failure reason; None in a report that leaves row text out")
    solver: str | None = Field(
        None, description="how the solver's last search ended, in numbers only (no row text, so redacted reports keep it)"
    )


_UNPARSEABLE_PREFIX = "the STL formula does not parse"  # the cascade's reason for a request's STL that fails to parse
_PROOF_PREFIX = "solver: unsatisfiable:"  # the solver backend's parse_error for a proof (app/solver/_backend.py)


def _solver_status(attempt: Attempt) -> str | None:
    """The solver's status on an attempt (`solved`, `unsatisfiable`, `gave_up`), None for one it did not make."""
    status = (attempt.solver_stats or {}).get("status")
    return status if isinstance(status, str) else None


def _proves_unsatisfiable(attempt: Attempt) -> bool:
    """The attempt carries the solver's proof that the spec cannot be satisfied: its `solver_stats` status, or,
    on an attempt stored without stats, the parse error the solver backend writes for a proof."""
    status = _solver_status(attempt)
    if status is not None:
        return status == "unsatisfiable"
    return (attempt.parse_error or "").startswith(_PROOF_PREFIX)


def is_proved_unsatisfiable(record: PlanRecord) -> bool:
    """A plan that did not succeed and in whose final run the solver proved the spec unsatisfiable (its proofs
    are sound, and only the task stage's search makes them: a proof is about the spec, not about one answer)."""
    return record.status != "succeeded" and any(_proves_unsatisfiable(attempt) for attempt in record.attempts)


def is_unparseable(record: PlanRecord) -> bool:
    """A plan that failed before any attempt because the row's STL formula does not parse."""
    return (
        record.status == "failed" and not record.attempts
        and (record.reason or "").startswith(_UNPARSEABLE_PREFIX)
    )


def failure_cause(record: PlanRecord) -> str | None:
    """A short, countable cause for a plan that did not succeed (None for a success)."""
    if record.status == "succeeded":
        return None
    if record.status == "cancelled":
        return "cancelled"
    reason = record.reason or ""
    if reason.startswith("worker error"):
        return "worker error"
    if "deadline of" in reason:
        return "deadline"
    if "LLM call budget" in reason:
        return "LLM call budget"
    if not record.attempts:
        if "does not parse" in reason:
            return "STL does not parse"
        if "cannot be planned for" in reason:
            return "STL independent of the robot"
        return "refused before any attempt"
    refused = [attempt for attempt in record.attempts if attempt.verdict != "pass"]
    last = refused[-1] if refused else record.attempts[-1]
    if last.verdict == "error":
        status = _solver_status(last)
        if status == "unsatisfiable":
            return f"{last.stage}: shown unsatisfiable"
        if status == "gave_up":
            return f"{last.stage}: planner gave up"
        why = f"{last.parse_error or ''} {last.explanation or ''}"
        if "gave up" in why:  # before "unsatisfiable": a search that gave up says the spec *may* be unsatisfiable
            return f"{last.stage}: planner gave up"
        if "unsatisfiable" in why:
            return f"{last.stage}: shown unsatisfiable"
        return f"{last.stage}: no usable answer"
    return f"{last.stage}: verification failed"


def solver_summary(record: PlanRecord) -> str | None:
    """The solver's own account of its last search on a plan that did not succeed, from its stats alone
    (what stopped it, effort used of budget, what it tried, best rho): no formula or region text, so a
    redacted report keeps it. None for a success or a plan the solver did not search."""
    if record.status == "succeeded":
        return None
    searched = [a for a in record.attempts if _solver_status(a) in ("gave_up", "unsatisfiable")]
    if not searched:
        return None
    last = searched[-1]
    stats = last.solver_stats or {}
    if stats.get("status") == "unsatisfiable":
        took = f" in {_number(stats['time_s'])} s" if stats.get("time_s") is not None else ""
        return f"{last.stage}: proved unsatisfiable{took}"
    stopped = {
        "effort": "gave up at the effort budget",
        "deadline": "stopped at the request's deadline",
        "cancelled": "cancelled",
    }.get(str(stats.get("stopped_by")))
    if stopped is None:  # no search ran: the spec lies beyond what the solver plans, or it cannot evaluate it
        return f"{last.stage}: gave up before searching"
    parts = [f"{last.stage}: {stopped}"]
    if stats.get("effort_budget") is not None:
        parts.append(f"{_number(stats.get('effort_used'))} of {_number(stats.get('effort_budget'))} effort units")
    if stats.get("evaluations") is not None:
        parts.append(f"{_number(stats['evaluations'])} plans evaluated")
    if stats.get("deadline_s") is not None and stats.get("stopped_by") == "deadline":
        parts.append(f"deadline {_number(stats['deadline_s'])} s")
    best = stats.get("best_rho", stats.get("rho"))
    parts.append(f"best rho {_number(best)}" if best is not None else "no feasible plan")
    return ", ".join(parts)


def _number(value: object) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return "?"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _mean(values: Sequence[float]) -> float | None:
    return statistics.fmean(values) if values else None


def _quantile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    position = q * (len(ordered) - 1)
    low, high = math.floor(position), math.ceil(position)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


def call_latencies(records: Iterable[PlanRecord]) -> list[float]:
    return [call.latency_s for record in records for attempt in record.attempts for call in attempt.calls]


def controller_source(record: PlanRecord) -> str | None:
    """Which controller drove the plan's final trajectory (`llm`, `cache`, `reference`): the backend of its
    last trajectory attempt, which the trajectory stage names after the controller it ran."""
    trajectories = [attempt for attempt in record.attempts if attempt.stage == "trajectory"]
    return trajectories[-1].backend if trajectories else None


def asked_llm_for_controller(record: PlanRecord) -> bool:
    """The plan's final run asked an LLM for a controller: it holds a `controller` attempt the LLM answered
    (the solver backends, and a plan whose controller came from the cache, hold none)."""
    return any(attempt.stage == "controller" and attempt.backend == "llm" for attempt in record.attempts)


def is_reference_fallback(record: PlanRecord) -> bool:
    """A success on the bundled reference controller because no LLM controller passed motional verification."""
    return (
        record.status == "succeeded" and controller_source(record) == "reference"
        and asked_llm_for_controller(record)
    )


def calls_of(record: PlanRecord) -> int:
    return sum(attempt.llm_calls for attempt in record.attempts)


def group_metrics(records: Sequence[PlanRecord]) -> GroupMetrics:
    rows = len(records)
    succeeded = [record for record in records if record.status == "succeeded"]
    calls = [calls_of(record) for record in records]
    prompt = sum(attempt.prompt_tokens for record in records for attempt in record.attempts)
    completion = sum(attempt.completion_tokens for record in records for attempt in record.attempts)
    walls = [record.wall_s for record in records if record.wall_s is not None]
    reference = sum(controller_source(record) == "reference" for record in succeeded)
    asked = sum(map(asked_llm_for_controller, records))
    fallbacks = sum(map(is_reference_fallback, records))
    unsatisfiable = sum(map(is_proved_unsatisfiable, records))
    unparseable = sum(map(is_unparseable, records))
    satisfiable = rows - unsatisfiable - unparseable
    return GroupMetrics(
        rows=rows,
        succeeded=len(succeeded),
        success_rate=len(succeeded) / rows if rows else None,
        clean_successes=sum(all(a.verdict == "pass" for a in record.attempts) for record in succeeded),
        reference_successes=reference,
        llm_controller_plans=asked,
        reference_fallbacks=fallbacks,
        success_rate_without_fallbacks=(len(succeeded) - fallbacks) / rows if asked else None,
        proved_unsatisfiable=unsatisfiable,
        unparseable=unparseable,
        success_rate_satisfiable=len(succeeded) / satisfiable if satisfiable else None,
        avg_llm_calls=sum(calls) / rows if rows else None,
        avg_time_per_call_s=_mean(call_latencies(records)),
        llm_calls=sum(calls),
        prompt_tokens=prompt,
        completion_tokens=completion,
        avg_tokens=(prompt + completion) / rows if rows else None,
        avg_attempts=_mean([len(record.attempts) for record in records]),
        avg_wall_s=_mean(walls),
        median_wall_s=_quantile(walls, 0.5),
        p90_wall_s=_quantile(walls, 0.9),
    )


def stage_metrics(records: Sequence[PlanRecord]) -> dict[str, StageMetrics]:
    """Per stage, over the plans that reached it; stages no plan reached are left out."""
    result: dict[str, StageMetrics] = {}
    for stage in STAGES:
        per_plan = [[a for a in record.attempts if a.stage == stage] for record in records]
        reaching = [attempts for attempts in per_plan if attempts]
        if not reaching:
            continue
        calls = sum(a.llm_calls for attempts in reaching for a in attempts)
        first_passed = sum(attempts[0].verdict == "pass" for attempts in reaching)
        result[stage] = StageMetrics(
            plans_reaching=len(reaching),
            attempts=sum(len(attempts) for attempts in reaching),
            passed=sum(a.verdict == "pass" for attempts in reaching for a in attempts),
            llm_calls=calls,
            avg_llm_calls=calls / len(reaching),
            first_try_passed=first_passed,
            first_try_rate=first_passed / len(reaching),
        )
    return result


def grouped(records: Sequence[PlanRecord], key: str, order: Sequence[str] = ()) -> dict[str, GroupMetrics]:
    """`group_metrics` per value of `key` ("difficulty", "scenario"), in `order` first, then sorted."""
    groups: dict[str, list[PlanRecord]] = {}
    for record in records:
        groups.setdefault(getattr(record, key), []).append(record)
    names = [name for name in order if name in groups] + sorted(set(groups) - set(order))
    return {name: group_metrics(groups[name]) for name in names}


def failure_causes(records: Iterable[PlanRecord]) -> dict[str, int]:
    counts = Counter(cause for cause in map(failure_cause, records) if cause is not None)
    return dict(sorted(counts.items(), key=lambda item: (-item[1], item[0])))


def plan_rows(records: Iterable[PlanRecord], *, with_reasons: bool = True) -> list[PlanRow]:
    """The per-plan table; `with_reasons=False` leaves the failure reasons (which quote the row's STL) out."""
    return [
        PlanRow(
            row_id=record.row_id, scenario=record.scenario, difficulty=record.difficulty, family=record.family,
            plan_id=record.plan_id,
            status=record.status, rho=record.rho, attempts=len(record.attempts), llm_calls=calls_of(record),
            prompt_tokens=sum(a.prompt_tokens for a in record.attempts),
            completion_tokens=sum(a.completion_tokens for a in record.attempts),
            wall_s=record.wall_s, runs=record.runs, failure_cause=failure_cause(record),
            reason=record.reason if with_reasons else None, solver=solver_summary(record),
        )
        for record in records
    ]
