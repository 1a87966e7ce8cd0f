"""`t3 plan`: run one plan in-process (no server), built like a worker's, and print the outcome and every attempt.

It admits the request as the API does (`app.admission`: budgets, horizon, a formula that depends
on the robot) and keeps a result as the worker does (the trajectory sample cap), under the same settings."""

from __future__ import annotations

import asyncio
import json
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, NoReturn, Optional, cast, get_args

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.status import Status
from rich.table import Table

from app.cascade import run_plan
from app.composition.backend import Wording, example_stl, planners_for
from app.composition.configuration import load_configuration
from app.composition.runner import file_controller_cache, trajectory_stage
from app.contracts import MemorySink, PlanRefused
from app.admission import admit, with_operator_defaults, within_trajectory_cap
from app.domain import FALLBACKS, Attempt, Backend, Budgets, PlanOutcome, PlanRequest, Stage
from app.llm import LlmClient
from app.resources import PlanResource, attempt_resource, in_process_state, plan_resource
from app.core.config import Settings
from app.scenarios import (
    GUIDE,
    Scenario,
    ScenarioError,
    ScenarioInvalid,
    ScenarioLimits,
    canonical_document,
    content_hash,
    load_scenario,
    read_document_file,
)
from app.stl import StlSyntaxError
from app.verification import LogicalMode


def plan(
    scenario: Optional[str] = typer.Option(None, "--scenario", help="scenario name (see `t3 scenarios`)"),
    scenario_file: Optional[Path] = typer.Option(
        None, "--scenario-file", help="plan on this scenario file instead (YAML, or JSON ending in .json), checked as "
        "`t3 scenarios validate` checks it",
    ),
    stl: Optional[str] = typer.Option(None, "--stl", help="timed STL over the scenario's regions"),
    instruction: Optional[str] = typer.Option(None, "--instruction", help="natural-language instruction"),
    backend: Optional[str] = typer.Option(
        None, "--backend", help=f"{' | '.join(Backend)} (default: llm when an LLM is configured)"
    ),
    fallback: Optional[str] = typer.Option(None, "--fallback", help="solver: repair when the LLM gives up"),
    model: Optional[str] = typer.Option(None, "--model", help="LLM model for every stage of this plan"),
    logical_mode: str = typer.Option(
        "relaxed", "--logical-mode", help="relaxed (sound) | untimed (the T3 authors' bound dropping)"
    ),
    solver_effort: Optional[int] = typer.Option(
        None, "--solver-effort", min=1, help="effort units per solver search (default: the solver's own)"
    ),
    deadline: Optional[float] = typer.Option(
        None, "--deadline", help="seconds the whole plan may take (the request's budgets.deadline_s; default: the "
        "service's); the solver's answer is otherwise decided by its effort alone"
    ),
    as_json: bool = typer.Option(False, "--json", help="print the plan resource as JSON"),
) -> None:
    """Plan one instruction or STL formula in-process and print the outcome and every attempt."""
    if not (stl or "").strip() and not (instruction or "").strip():
        if stl is not None:  # `--stl ''`: a formula was meant, not an instruction for an LLM
            _fail(f"--stl is empty: give a formula over the scenario's regions (`t3 scenarios {scenario}` lists them)")
        _fail("give --stl FORMULA or --instruction TEXT (or both)")
    if (scenario is None) == (scenario_file is None):
        _fail("give --scenario NAME or --scenario-file FILE (one of them)")
    if logical_mode not in get_args(LogicalMode):
        _fail(f"--logical-mode must be relaxed or untimed, not {logical_mode!r}")
    mode = cast(LogicalMode, logical_mode)
    if backend is not None and backend not in list(Backend):
        _fail(f"--backend must be one of {', '.join(Backend)}, not {backend!r}")
    if deadline is not None and not deadline > 0:
        _fail(f"--deadline must be a number of seconds above 0, not {deadline:g}")
    if fallback not in (None, *FALLBACKS):
        _fail(f"--fallback can only be {' or '.join(FALLBACKS)}, not {fallback!r}")
    configuration = load_configuration()
    loaded = _scenario(scenario, scenario_file, configuration.service)
    try:
        request = PlanRequest(
            scenario=loaded.name, stl=stl, instruction=instruction, backend=backend, fallback=fallback, model=model,
            budgets=Budgets(solver_effort=solver_effort, **({} if deadline is None else {"deadline_s": deadline})),
        )
    except ValidationError as exc:
        _fail("; ".join(f"--{'.'.join(map(str, error['loc'])).replace('_', '-')}: {error['msg']}" for error in exc.errors()))
    request = with_operator_defaults(request, configuration.service)
    try:
        admit(request, loaded, configuration.service)
        planners = planners_for(request, configuration.llm, _cli_wording(loaded))
    except StlSyntaxError as exc:
        _fail(f"--stl does not parse:\n{exc}")
    except PlanRefused as refused:
        _fail(str(refused))
    stage = trajectory_stage(configuration, file_controller_cache(configuration))
    ran = request.model_copy(update={"backend": planners.name})

    async def go(sink: MemorySink) -> tuple[PlanOutcome, list[Attempt]]:
        async with LlmClient.from_settings(configuration.llm) as client:
            outcome = await run_plan(
                ran, scenario=loaded, planners=planners, trajectory_stage=stage, sink=sink,
                llm_client=client, llm_settings=configuration.llm, logical_mode=mode,
            )
        return within_trajectory_cap(outcome, configuration.service), sink.attempts

    started_at = datetime.now(timezone.utc)
    if not sys.stderr.isatty():  # the spinner is stderr's only: with --json on a terminal, stdout stays JSON
        outcome, attempts = asyncio.run(go(MemorySink()))
    else:
        with Console(stderr=True).status("planning: starting", spinner="dots") as status:
            outcome, attempts = asyncio.run(go(_ProgressSink(status)))
    state = in_process_state(ran, outcome, attempts, started_at=started_at, finished_at=datetime.now(timezone.utc))
    resource = plan_resource(ran, outcome, state, resource_type=PlanResource).model_copy(
        update={"scenario_hash": content_hash(canonical_document(loaded))}
    )
    document = _plan_document(resource, attempts)
    if as_json:
        typer.echo(json.dumps(document, indent=2))
    else:
        _print(document)
    raise typer.Exit(0 if outcome.status == "succeeded" else 1)


def _cli_wording(scenario: Scenario) -> Wording:
    """The refusals' advice in this command's options: `--stl` over a region of `scenario`, `t3 scenarios`."""
    stl = example_stl(scenario)
    example = "" if stl is None else f", for example --stl '{stl}'"

    def send_stl(name: str) -> str:
        return (
            f"pass --stl instead, a formula over the scenario's regions (`t3 scenarios {name}` lists them, with "
            f"examples; the language: {GUIDE}){example}; with --backend left out it runs on the LLM-free solver "
            "backend"
        )

    return Wording(send_stl, lambda backend: f"--backend {backend}", "leave --backend out")


def _scenario(name: str | None, file: Path | None, settings: Settings) -> Scenario:
    """The named scenario of the scenarios folder, or the file's, checked as the API checks a user's map
    (a file may take a built-in's name here: nothing else in this process could mean it)."""
    try:
        if file is not None:
            return read_document_file(file, limits=ScenarioLimits.from_settings(settings))
        assert name is not None
        return load_scenario(name, settings.scenarios_dir)
    except ScenarioInvalid as invalid:
        _fail(f"{file}: {invalid}")
    except ScenarioError as exc:
        _fail(str(exc))


class _ProgressSink(MemorySink):
    """Keeps the attempts and shows the latest one, or the running stage's progress, on a spinner line."""

    def __init__(self, status: Status) -> None:
        super().__init__()
        self._status = status

    async def stage_started(self, stage: Stage) -> None:
        await super().stage_started(stage)
        self._status.update(f"planning: the {stage} stage started ({len(self.attempts)} attempts so far)")

    async def record(self, attempt: Attempt) -> None:
        await super().record(attempt)
        self._status.update(
            f"planning: {attempt.stage} try {attempt.index + 1}: {attempt.verdict}, rho {_number(attempt.rho)} "
            f"({len(self.attempts)} attempts so far)"
        )

    async def progress(self, stage: Stage, data: dict[str, Any]) -> None:
        self._status.update(f"planning: {stage}: {_progress_text(data)}")


def _progress_text(data: dict[str, Any]) -> str:
    """A progress report in words: the solver's effort and best rho, or how long the model has been asked."""
    if data["phase"] == "waiting":
        return f"try {data['try']}: waiting for the model, {data['waiting_s']:.0f} s"
    return (
        f"solver {data['phase']}, effort {data['effort_used']:,} of {data['effort_budget']:,}, "
        f"best rho {_number(data['best_rho'])}"
    )


def _plan_document(resource: PlanResource, attempts: list[Attempt]) -> dict[str, Any]:
    """What `t3 plan --json` prints: the plan resource (GET /plans/{id}) plus one in-process-only key,
    `data`, the attempts as the attempts page (GET /plans/{id}/attempts) lists them."""
    # Through model_dump_json: it writes infinite robustness as "Infinity" strings, as the API does.
    return {
        **json.loads(resource.model_dump_json()),
        "data": [json.loads(attempt_resource(attempt, seq).model_dump_json()) for seq, attempt in enumerate(attempts)],
    }


def _print(resource: dict[str, Any]) -> None:
    console = Console()
    attempts = Table(title="Attempts", show_lines=False, expand=True)
    for column in ("#", "stage", "backend", "verdict", "rho", "calls", "latency s", "explanation / error"):
        attempts.add_column(column)
    for attempt in resource["data"]:
        note = (attempt["explanation"] or attempt["parse_error"] or "").strip().splitlines()
        note = note[0] if note else ""
        attempts.add_row(
            str(attempt["index"]), attempt["stage"], attempt["backend"], attempt["verdict"],
            _number(attempt["rho"]), str(len(attempt["calls"])), f"{attempt['latency_s']:.3f}",
            note if len(note) <= 100 else note[:97] + "...",
        )
    console.print(attempts)
    if resource["timed_waypoints"]:
        console.print("timed waypoints (x, y, t): " + ", ".join(
            f"({p['x']:g}, {p['y']:g}, {p['t']:g})" for p in resource["timed_waypoints"]
        ), markup=False, highlight=False)
    if resource["trajectory"]:
        samples = resource["trajectory"]
        console.print(f"trajectory: {len(samples)} samples, t = 0 .. {samples[-1]['t']:g} s, ends at "
                      f"({samples[-1]['x']:.2f}, {samples[-1]['y']:.2f})")
    colour = "green" if resource["status"] == "succeeded" else "red"
    console.print(f"[{colour}]{resource['status']}[/{colour}]  rho {_number(resource['rho'])}  "
                  f"attempts {resource['attempts']}  LLM calls {resource['llm_calls']}")
    console.print(f"STL: {resource['stl']}", markup=False, highlight=False)
    if resource["reason"]:
        console.print(f"reason: {resource['reason']}", markup=False, highlight=False)


def _number(value: Any) -> str:
    return "" if value is None else (value if isinstance(value, str) else f"{value:.3g}")


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)
