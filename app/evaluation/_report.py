"""The evaluation report: one JSON document (`EvalReport`), its Markdown rendering and the paper's rows."""

from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.evaluation._dataset import DIFFICULTIES
from app.evaluation._metrics import (
    GroupMetrics,
    PlanRecord,
    PlanRow,
    StageMetrics,
    failure_causes,
    group_metrics,
    grouped,
    plan_rows,
    stage_metrics,
)

SCHEMA_VERSION: Literal["t3-eval/1"] = "t3-eval/1"
PAPER_ROWS_FILE = Path(__file__).with_name("paper_rows.yaml")
DIFFICULTY_ORDER = (*DIFFICULTIES, "unknown")

_CONFIG = ConfigDict(extra="forbid", ser_json_inf_nan="strings")


class ReportError(ValueError):
    """A report file that cannot be read; the message names the file."""


class EvalReport(BaseModel):
    model_config = _CONFIG

    schema_version: Literal["t3-eval/1"] = SCHEMA_VERSION
    run: str
    dataset: str
    dataset_sha256: str
    scenario: str
    backend: str | None
    model: str | None
    concurrency: int
    created_at: datetime
    eval_wall_s: float | None = Field(description="wall time of the last `t3 eval` invocation of this run")
    difficulty_source: str = Field(description="given | derived | mixed")
    difficulty_note: str | None
    redacted: bool = Field(
        False, description="row text left out: no instruction, STL or failure reason (their explanations quote the "
        "STL), only ids, difficulty, status, cause and numbers; the default for a dataset outside the repository"
    )
    rows_in_dataset: int
    rows_evaluated: int
    command: str | None = Field(None, description="the `t3 eval` command that reproduces the run")
    unfinished_rows: list[str] = Field(default_factory=list, description="rows whose plan has not finished")
    discarded_attempts: int = Field(description="attempts of interrupted runs, not counted in the metrics")
    overall: GroupMetrics
    by_difficulty: dict[str, GroupMetrics]
    by_scenario: dict[str, GroupMetrics]
    stages: dict[str, StageMetrics]
    failure_causes: dict[str, int]
    plans: list[PlanRow]

    def deterministic(self) -> dict:
        """The results without times, dates, plan ids and interruptions: what two runs with a deterministic
        LLM must agree on (in different databases, interrupted and resumed or not)."""
        timing = {"avg_time_per_call_s", "avg_wall_s", "median_wall_s", "p90_wall_s", "wall_s", "plan_id", "runs"}
        data = self.model_dump(mode="json", exclude={"created_at", "eval_wall_s", "discarded_attempts", "command"})

        def strip(value):
            if isinstance(value, dict):
                return {key: strip(item) for key, item in value.items() if key not in timing}
            if isinstance(value, list):
                return [strip(item) for item in value]
            return value

        return strip(data)


def build_report(
    records: Sequence[PlanRecord],
    *,
    run: str,
    dataset: str,
    dataset_sha256: str,
    scenario: str,
    backend: str | None,
    model: str | None,
    concurrency: int,
    created_at: datetime,
    eval_wall_s: float | None,
    difficulty_source: str,
    difficulty_note: str | None,
    rows_in_dataset: int,
    unfinished_rows: Sequence[str] = (),
    command: str | None = None,
    redacted: bool = False,
) -> EvalReport:
    """The report of the finished plans in `records` (unfinished ones are listed, not measured); `redacted`
    leaves the rows' text out (see `EvalReport.redacted`)."""
    ordered = sorted(records, key=lambda record: record.row_id)
    return EvalReport(
        run=run, dataset=dataset, dataset_sha256=dataset_sha256, scenario=scenario, backend=backend, model=model,
        concurrency=concurrency, created_at=created_at, eval_wall_s=eval_wall_s,
        difficulty_source=difficulty_source, difficulty_note=difficulty_note, redacted=redacted,
        rows_in_dataset=rows_in_dataset,
        rows_evaluated=len(ordered), command=command, unfinished_rows=sorted(unfinished_rows),
        discarded_attempts=sum(record.discarded_attempts for record in ordered),
        overall=group_metrics(ordered),
        by_difficulty=grouped(ordered, "difficulty", DIFFICULTY_ORDER),
        by_scenario=grouped(ordered, "scenario"),
        stages=stage_metrics(ordered),
        failure_causes=failure_causes(ordered),
        plans=plan_rows(ordered, with_reasons=not redacted),
    )


def write_report_json(report: EvalReport, path: Path) -> None:
    path.write_text(report.model_dump_json(indent=2) + "\n", encoding="utf-8")


def load_report(path: Path) -> EvalReport:
    try:
        return EvalReport.model_validate_json(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ReportError(f"{path}: cannot read the report ({exc.strerror or exc})") from None
    except ValidationError as exc:
        error = exc.errors()[0]
        where = ".".join(str(part) for part in error["loc"])
        raise ReportError(f"{path}: not a t3 eval report ({where}: {error['msg']})") from None


# --- the paper's rows -------------------------------------------------------------------------------


class PaperRow(BaseModel):
    model_config = ConfigDict(extra="forbid")

    method: str
    model: str | None = None
    scenario: str | None = None
    success_rate: dict[str, float | None] = Field(default_factory=dict)
    avg_llm_calls: float | None = None
    avg_time_per_call_s: float | None = None


class PaperRows(BaseModel):
    model_config = ConfigDict(extra="forbid")

    source: str
    filled: bool
    rows: list[PaperRow]


def load_paper_rows(path: Path = PAPER_ROWS_FILE) -> PaperRows:
    try:
        return PaperRows.model_validate(yaml.safe_load(path.read_text(encoding="utf-8")))
    except (OSError, yaml.YAMLError, ValidationError) as exc:
        raise ReportError(f"{path}: the paper's rows cannot be read: {exc}") from None


# --- Markdown ---------------------------------------------------------------------------------------


def _pct(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{100 * value:.{digits}f} %"


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _cell(text: str | None) -> str:
    return (text or "").replace("|", "\\|").replace("\n", " ")


def render_markdown(report: EvalReport, paper: PaperRows | None, plots: Sequence[str] = ()) -> str:
    """The report as Markdown: Table II's quantities (ours beside the paper's), breakdowns, plots."""
    lines: list[str] = []
    add = lines.append
    title_model = f", model {report.model}" if report.model else ""
    add(f"# T3 evaluation: {report.run}")
    add("")
    add(f"Backend **{report.backend or 'configured default'}**{title_model}, scenario **{report.scenario}**, "
        f"dataset `{report.dataset}` ({report.rows_evaluated} of {report.rows_in_dataset} rows evaluated, "
        f"sha256 `{report.dataset_sha256[:12]}`), concurrency {report.concurrency}, "
        f"generated {report.created_at:%Y-%m-%d %H:%M} UTC by `t3 eval`.")
    add("")
    if report.command:
        add(f"Reproduce from the repository root (a run resumes while its evaluation database is there): "
            f"`{report.command}`")
        add("")
    if report.unfinished_rows:
        add(f"**Incomplete:** {len(report.unfinished_rows)} rows have no finished plan yet "
            f"(re-run the same command to resume): {', '.join(report.unfinished_rows[:10])}"
            f"{' ...' if len(report.unfinished_rows) > 10 else ''}.")
        add("")
    add("Success: the plan's final trajectory satisfies every spatial, temporal and kinematic constraint "
        "(status succeeded, rho >= 0 on the full specification with the scenario's standing rules). "
        "LLM calls count every HTTP request (retries included); time per call is their mean latency.")
    add("")
    if report.redacted:
        add(f"**Row text left out.** The dataset lives outside this repository, so this report names its rows by "
            "id only: no instruction, no STL and no failure reason (the reasons quote the formulas), just "
            "difficulty, status, failure cause and numbers. `t3 eval --no-redact` keeps the text, for a report "
            "that is not committed.")
        add("")
    derived = report.difficulty_source != "given"
    if derived:
        mixed = " for the rows without one" if report.difficulty_source == "mixed" else ""
        add(f"> **Difficulty is derived, not given**{mixed}: "
            f"{report.difficulty_note or 'the rows carry no difficulty'}. The columns marked *(derived)* are "
            "indicative only, not comparable with the paper's graded columns.")
        add("")
    elif report.difficulty_note:
        add(f"Difficulty: {report.difficulty_note}.")
        add("")

    add("## Table II: success rate and cost")
    add("")
    header = ["Method", "Model", "Scenario", *[d.capitalize() for d in DIFFICULTIES], "Overall",
              "Avg LLM calls", "Avg time / call (s)"]
    add("| " + " | ".join(header) + " |")
    add("|" + "---|" * len(header))
    ours = [f"**T3 (ours, {report.backend or 'default'})**", _cell(report.model) or "–", report.scenario]
    mark = " *(derived)*" if derived else ""
    ours += [_pct(report.by_difficulty[d].success_rate) + mark if d in report.by_difficulty else "–"
             for d in DIFFICULTIES]
    ours += [_pct(report.overall.success_rate), _num(report.overall.avg_llm_calls),
             _num(report.overall.avg_time_per_call_s, 3)]
    add("| " + " | ".join(ours) + " |")
    if report.overall.reference_fallbacks:
        alone = [f"T3 (ours, {report.backend or 'default'}), reference fallbacks counted as failures",
                 _cell(report.model) or "–", report.scenario]
        alone += [_pct(report.by_difficulty[d].success_rate_without_fallbacks) + mark if d in report.by_difficulty
                  else "–" for d in DIFFICULTIES]
        alone += [_pct(report.overall.success_rate_without_fallbacks), "–", "–"]
        add("| " + " | ".join(alone) + " |")
    if report.overall.proved_unsatisfiable or report.overall.unparseable:
        fair = [f"T3 (ours, {report.backend or 'default'}), on the satisfiable rows (proved unsatisfiable and "
                "unparseable rows set aside)", _cell(report.model) or "–", report.scenario]
        fair += [_pct(report.by_difficulty[d].success_rate_satisfiable) + mark if d in report.by_difficulty
                 else "–" for d in DIFFICULTIES]
        fair += [_pct(report.overall.success_rate_satisfiable), "–", "–"]
        add("| " + " | ".join(fair) + " |")
    published = [row for row in paper.rows if row.scenario in (None, report.scenario)] if paper else []
    if paper is not None:
        for row in published:
            cells = [f"{_cell(row.method)} (paper)", _cell(row.model) or "–", _cell(row.scenario) or "–"]
            cells += [_pct(row.success_rate.get(d), 2) for d in (*DIFFICULTIES, "overall")]  # as published
            cells += [_num(row.avg_llm_calls), _num(row.avg_time_per_call_s, 3)]
            add("| " + " | ".join(cells) + " |")
        add("")
        if not published:
            add(f"`app/evaluation/paper_rows.yaml` has no row of the paper for the {report.scenario} scenario.")
        elif not paper.filled:
            add(f"The paper's rows ({paper.source}) are **not filled in**: the published numbers were not "
                "available to us; `app/evaluation/paper_rows.yaml` holds them as data, to be copied from the "
                "paper. A dash is a missing value, never a zero.")
        else:
            add(f"Paper rows: {paper.source}, as published (not re-measured here).")
    add("")

    add(_controller_sources(report.overall))
    add("")
    add(f"Rows the solver proved unsatisfiable: {report.overall.proved_unsatisfiable}; rows whose STL does not "
        f"parse: {report.overall.unparseable} (both counted apart from the misses); success rate on the "
        f"satisfiable rows ({_satisfiable_rows(report.overall)} of {report.overall.rows}) "
        f"{_pct(report.overall.success_rate_satisfiable)} (raw: {_pct(report.overall.success_rate)}).")
    add("")
    add("## By difficulty")
    add("")
    _group_table(lines, "Difficulty (derived)" if derived else "Difficulty", report.by_difficulty)
    if len(report.by_scenario) > 1:
        add("## By scenario")
        add("")
        _group_table(lines, "Scenario", report.by_scenario)

    add("## Per stage")
    add("")
    add("| Stage | Plans reaching | Attempts | Passed | First-try pass | LLM calls | Calls / plan reaching |")
    add("|---|---|---|---|---|---|---|")
    for stage, metrics in report.stages.items():
        add(f"| {stage} | {metrics.plans_reaching} | {metrics.attempts} | {metrics.passed} | "
            f"{metrics.first_try_passed} ({_pct(metrics.first_try_rate)}) | {metrics.llm_calls} | "
            f"{_num(metrics.avg_llm_calls)} |")
    add("")

    overall = report.overall
    add("## Cost")
    add("")
    add(f"- LLM calls: {overall.llm_calls} in all, {_num(overall.avg_llm_calls)} per instruction; "
        f"mean latency {_num(overall.avg_time_per_call_s, 3)} s")
    add(f"- Tokens: {overall.prompt_tokens} prompt + {overall.completion_tokens} completion "
        f"({_num(overall.avg_tokens, 0)} per instruction)")
    add(f"- Wall time per plan: mean {_num(overall.avg_wall_s)} s, median {_num(overall.median_wall_s)} s, "
        f"p90 {_num(overall.p90_wall_s)} s; this invocation took {_num(report.eval_wall_s, 1)} s")
    add(f"- Clean successes (no refused attempt at any stage): {overall.clean_successes} of {overall.succeeded}")
    if report.discarded_attempts:
        add(f"- {report.discarded_attempts} attempts of interrupted runs were discarded (their plans re-ran)")
    add("")

    add("## Failure causes")
    add("")
    if report.failure_causes:
        add("| Cause | Plans |")
        add("|---|---|")
        for cause, count in report.failure_causes.items():
            add(f"| {_cell(cause)} | {count} |")
    else:
        add("No plan failed.")
    add("")

    if plots:
        add("## Plots")
        add("")
        for plot in plots:
            add(f"![{Path(plot).stem.replace('_', ' ')}]({plot})")
            add("")

    failed = [row for row in report.plans if row.status != "succeeded"]
    if failed:
        add("## Plans that did not succeed")
        add("")
        header = ["Row", "Difficulty", "Status", "Cause", "Solver"] + ([] if report.redacted else ["Reason"])
        add("| " + " | ".join(header) + " |")
        add("|" + "---|" * len(header))
        for plan in failed:
            cells = [_cell(plan.row_id), plan.difficulty, plan.status, _cell(plan.failure_cause), _cell(plan.solver or "")]
            if not report.redacted:
                text = " ".join((plan.reason or "").split())
                cells.append(_cell(text[:160] + ("..." if len(text) > 160 else "")))
            add("| " + " | ".join(cells) + " |")
        add("")
    add("Every plan, with its id in the evaluation database, is in the JSON report beside this file.")
    return "\n".join(lines) + "\n"


def _controller_sources(overall: GroupMetrics) -> str:
    """Which controllers drove the successes, and how many of them were reference fallbacks."""
    others = overall.succeeded - overall.reference_successes
    if not overall.llm_controller_plans:
        return (f"No LLM controller was asked, so no plan fell back: the bundled reference controller drove "
                f"{overall.reference_successes} of {overall.succeeded} successes"
                f"{f' and a cached controller the other {others}' if others else ''}.")
    return (f"Plans that asked an LLM for a controller: {overall.llm_controller_plans}. Reference fallbacks (no LLM "
            f"controller passed motional verification, the bundled reference controller drove the plan): "
            f"{overall.reference_fallbacks} of {overall.succeeded} successes; success rate without them "
            f"{_pct(overall.success_rate_without_fallbacks)}.")


def _satisfiable_rows(metrics: GroupMetrics) -> int:
    return metrics.rows - metrics.proved_unsatisfiable - metrics.unparseable


def _group_table(lines: list[str], label: str, groups: dict[str, GroupMetrics]) -> None:
    lines.append(f"| {label} | Rows | Succeeded | Success rate | Proved unsatisfiable | Unparseable | "
                 "Success rate (satisfiable) | Avg LLM calls | Avg time / call (s) | Avg tokens | Avg wall (s) |")
    lines.append("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, metrics in groups.items():
        lines.append(
            f"| {name} | {metrics.rows} | {metrics.succeeded} | {_pct(metrics.success_rate)} | "
            f"{metrics.proved_unsatisfiable} | {metrics.unparseable} | {_pct(metrics.success_rate_satisfiable)} | "
            f"{_num(metrics.avg_llm_calls)} | {_num(metrics.avg_time_per_call_s, 3)} | "
            f"{_num(metrics.avg_tokens, 0)} | {_num(metrics.avg_wall_s)} |"
        )
    lines.append("")
