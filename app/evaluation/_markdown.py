"""The report as Markdown: one function per section, each returning its lines; `render_markdown` joins them."""

from collections.abc import Sequence
from pathlib import Path

from app.evaluation._dataset import DIFFICULTIES
from app.evaluation._metrics import GroupMetrics, StageMetrics
from app.evaluation._report import EvalReport, PaperRow, PaperRows

Lines = list[str]


def render_markdown(report: EvalReport, paper: PaperRows | None, plots: Sequence[str] = ()) -> str:
    """The report as Markdown: Table II's quantities (ours beside the paper's), breakdowns, plots."""
    sections = [
        _heading(report),
        _notes(report),
        _table_ii(report, paper),
        _summary(report.overall),
        _breakdowns(report),
        _stages(report.stages),
        _cost(report),
        _failure_causes(report.failure_causes),
        _plots(plots),
        _failed_plans(report),
    ]
    lines = [line for section in sections for line in section]
    lines.append("Every plan, with its id in the evaluation database, is in the JSON report beside this file.")
    return "\n".join(lines) + "\n"


def _pct(value: float | None, digits: int = 1) -> str:
    return "–" if value is None else f"{100 * value:.{digits}f} %"


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _cell(text: str | None) -> str:
    return (text or "").replace("|", "\\|").replace("\n", " ")


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _table_head(header: Sequence[str]) -> Lines:
    return [_row(header), "|" + "---|" * len(header)]


def _derived(report: EvalReport) -> bool:
    return report.difficulty_source != "given"


# --- the opening -------------------------------------------------------------------------------------


def _heading(report: EvalReport) -> Lines:
    """Title, what ran on what, and how to run it again."""
    title_model = f", model {report.model}" if report.model else ""
    lines = [
        f"# T3 evaluation: {report.run}",
        "",
        f"Backend **{report.backend or 'configured default'}**{title_model}, scenario **{report.scenario}**, "
        f"dataset `{report.dataset}` ({report.rows_evaluated} of {report.rows_in_dataset} rows evaluated, "
        f"sha256 `{report.dataset_sha256[:12]}`), concurrency {report.concurrency}, "
        f"generated {report.created_at:%Y-%m-%d %H:%M} UTC by `t3 eval`.",
        "",
    ]
    lines += _scenario_and_split(report)
    if report.command:
        lines += [f"Reproduce from the repository root (a run resumes while its evaluation database is there): "
                  f"`{report.command}`", ""]
    return lines


def _scenario_and_split(report: EvalReport) -> Lines:
    """Which map the plans ran on (name and content hash), and which split of a built dataset they are."""
    lines: Lines = []
    if report.scenario_hash is not None:
        where = (f"a user's map from `{report.scenario_file}`, version {report.scenario_version} in the evaluation "
                 "database" if report.scenario_file is not None else "built-in")
        lines += [f"Scenario `{report.scenario}`: {where}, content sha256 `{report.scenario_hash}`.", ""]
    if report.dataset_split is not None:
        families = ", ".join(report.by_family) or "none"
        lines += [f"Rows: the specs of the **{report.dataset_split} split** of the `t3 dataset build` folder "
                  f"`{report.dataset}` (spec families: {families}), STL only, as the dataset's examples prompt for "
                  "them.", ""]
    return lines


def _notes(report: EvalReport) -> Lines:
    """What a reader must know before the numbers: rows missing, what success means, text left out,
    where the difficulties came from."""
    lines: Lines = []
    if report.unfinished_rows:
        lines += [f"**Incomplete:** {len(report.unfinished_rows)} rows have no finished plan yet "
                  f"(re-run the same command to resume): {', '.join(report.unfinished_rows[:10])}"
                  f"{' ...' if len(report.unfinished_rows) > 10 else ''}.", ""]
    lines += ["Success: the plan's final trajectory satisfies every spatial, temporal and kinematic constraint "
              "(status succeeded, rho >= 0 on the full specification with the scenario's standing rules). "
              "LLM calls count every HTTP request (retries included); time per call is their mean latency.", ""]
    if report.redacted:
        lines += ["**Row text left out.** The dataset lives outside this repository, so this report names its rows by "
                  "id only: no instruction, no STL and no failure reason (the reasons quote the formulas), just "
                  "difficulty, status, failure cause and numbers. `t3 eval --no-redact` keeps the text, for a report "
                  "that is not committed.", ""]
    if _derived(report):
        mixed = " for the rows without one" if report.difficulty_source == "mixed" else ""
        lines += [f"> **Difficulty is derived, not given**{mixed}: "
                  f"{report.difficulty_note or 'the rows carry no difficulty'}. The columns marked *(derived)* are "
                  "indicative only, not comparable with the paper's graded columns.", ""]
    elif report.difficulty_note:
        lines += [f"Difficulty: {report.difficulty_note}.", ""]
    return lines


# --- Table II ----------------------------------------------------------------------------------------


def _table_ii(report: EvalReport, paper: PaperRows | None) -> Lines:
    """Our rows (raw; without reference fallbacks; on the satisfiable rows) and the paper's, then a note
    on where the paper's come from."""
    header = ["Method", "Model", "Scenario", *[d.capitalize() for d in DIFFICULTIES], "Overall",
              "Avg LLM calls", "Avg time / call (s)"]
    lines = ["## Table II: success rate and cost", "", *_table_head(header), *_our_rows(report)]
    if paper is None:
        return lines + [""]
    published = [row for row in paper.rows if row.scenario in (None, report.scenario)]
    if not published and report.scenario_file is not None:  # a user's map: the paper's maps, for reference
        lines += [_paper_row(row) for row in paper.rows]
        return lines + ["", _paper_note_elsewhere(report, paper), ""]
    lines += [_paper_row(row) for row in published]
    return lines + ["", _paper_note(report, paper, published), ""]


def _our_rows(report: EvalReport) -> Lines:
    backend = report.backend or "default"
    overall = report.overall
    rows = [_our_row(report, f"**T3 (ours, {backend})**", "success_rate",
                     [_num(overall.avg_llm_calls), _num(overall.avg_time_per_call_s, 3)])]
    if overall.reference_fallbacks:
        rows.append(_our_row(report, f"T3 (ours, {backend}), reference fallbacks counted as failures",
                             "success_rate_without_fallbacks", ["–", "–"]))
    if overall.proved_unsatisfiable or overall.unparseable:
        rows.append(_our_row(report, f"T3 (ours, {backend}), on the satisfiable rows (proved unsatisfiable and "
                             "unparseable rows set aside)", "success_rate_satisfiable", ["–", "–"]))
    return rows


def _our_row(report: EvalReport, method: str, rate: str, cost: list[str]) -> str:
    """One of our rows of Table II: the success rate named `rate` per difficulty and overall, then `cost`."""
    mark = " *(derived)*" if _derived(report) else ""
    by_difficulty = [_pct(getattr(report.by_difficulty[d], rate)) + mark if d in report.by_difficulty else "–"
                     for d in DIFFICULTIES]
    scenario = report.scenario
    if report.scenario_file is not None and report.scenario_hash is not None:
        scenario += f" (user map, sha256 `{report.scenario_hash[:12]}`)"
    return _row([method, _cell(report.model) or "–", _cell(scenario), *by_difficulty,
                 _pct(getattr(report.overall, rate)), *cost])


def _paper_row(row: PaperRow) -> str:
    cells = [f"{_cell(row.method)} (paper)", _cell(row.model) or "–", _cell(row.scenario) or "–"]
    cells += [_pct(row.success_rate.get(d), 2) for d in (*DIFFICULTIES, "overall")]  # as published
    return _row(cells + [_num(row.avg_llm_calls), _num(row.avg_time_per_call_s, 3)])


def _paper_note(report: EvalReport, paper: PaperRows, published: list[PaperRow]) -> str:
    if not published:
        return f"`app/evaluation/paper_rows.yaml` has no row of the paper for the {report.scenario} scenario."
    if not paper.filled:
        return (f"The paper's rows ({paper.source}) are **not filled in**: the published numbers were not "
                "available to us; `app/evaluation/paper_rows.yaml` holds them as data, to be copied from the "
                "paper. A dash is a missing value, never a zero.")
    return f"Paper rows: {paper.source}, as published (not re-measured here)."


def _paper_note_elsewhere(report: EvalReport, paper: PaperRows) -> str:
    filled = "as published" if paper.filled else "**not filled in** (a dash is a missing value)"
    return (f"The paper has no row for `{report.scenario}`, a user's map: its rows ({paper.source}, {filled}) are "
            "on its own maps and test sets, shown for reference, not for a row-by-row comparison.")


def _summary(overall: GroupMetrics) -> Lines:
    """Where the successes' controllers came from, and the rows set apart from the misses."""
    satisfiable = overall.rows - overall.proved_unsatisfiable - overall.unparseable
    return [
        _controller_sources(overall),
        "",
        f"Rows the solver proved unsatisfiable: {overall.proved_unsatisfiable}; rows whose STL does not "
        f"parse: {overall.unparseable} (both counted apart from the misses); success rate on the "
        f"satisfiable rows ({satisfiable} of {overall.rows}) "
        f"{_pct(overall.success_rate_satisfiable)} (raw: {_pct(overall.success_rate)}).",
        "",
    ]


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


# --- breakdowns and costs ----------------------------------------------------------------------------


def _breakdowns(report: EvalReport) -> Lines:
    lines = ["## By difficulty", "", *_group_table("Difficulty (derived)" if _derived(report) else "Difficulty",
                                                   report.by_difficulty)]
    if len(report.by_scenario) > 1:
        lines += ["## By scenario", "", *_group_table("Scenario", report.by_scenario)]
    if report.by_family:
        lines += ["## By spec family", "", *_group_table("Family", report.by_family)]
    return lines


def _group_table(label: str, groups: dict[str, GroupMetrics]) -> Lines:
    lines = _table_head([label, "Rows", "Succeeded", "Success rate", "Proved unsatisfiable", "Unparseable",
                         "Success rate (satisfiable)", "Avg LLM calls", "Avg time / call (s)", "Avg tokens",
                         "Avg wall (s)"])
    for name, metrics in groups.items():
        lines.append(_row([
            name, str(metrics.rows), str(metrics.succeeded), _pct(metrics.success_rate),
            str(metrics.proved_unsatisfiable), str(metrics.unparseable), _pct(metrics.success_rate_satisfiable),
            _num(metrics.avg_llm_calls), _num(metrics.avg_time_per_call_s, 3), _num(metrics.avg_tokens, 0),
            _num(metrics.avg_wall_s),
        ]))
    return lines + [""]


def _stages(stages: dict[str, StageMetrics]) -> Lines:
    lines = ["## Per stage", "", *_table_head(["Stage", "Plans reaching", "Attempts", "Passed", "First-try pass",
                                               "LLM calls", "Calls / plan reaching"])]
    for stage, metrics in stages.items():
        lines.append(_row([
            stage, str(metrics.plans_reaching), str(metrics.attempts), str(metrics.passed),
            f"{metrics.first_try_passed} ({_pct(metrics.first_try_rate)})", str(metrics.llm_calls),
            _num(metrics.avg_llm_calls),
        ]))
    return lines + [""]


def _cost(report: EvalReport) -> Lines:
    overall = report.overall
    lines = [
        "## Cost",
        "",
        f"- LLM calls: {overall.llm_calls} in all, {_num(overall.avg_llm_calls)} per instruction; "
        f"mean latency {_num(overall.avg_time_per_call_s, 3)} s",
        f"- Tokens: {overall.prompt_tokens} prompt + {overall.completion_tokens} completion "
        f"({_num(overall.avg_tokens, 0)} per instruction)",
        f"- Wall time per plan: mean {_num(overall.avg_wall_s)} s, median {_num(overall.median_wall_s)} s, "
        f"p90 {_num(overall.p90_wall_s)} s; this invocation took {_num(report.eval_wall_s, 1)} s",
        f"- Clean successes (no refused attempt at any stage): {overall.clean_successes} of {overall.succeeded}",
    ]
    if report.discarded_attempts:
        lines.append(f"- {report.discarded_attempts} attempts of interrupted runs were discarded (their plans re-ran)")
    return lines + [""]


def _failure_causes(causes: dict[str, int]) -> Lines:
    if not causes:
        return ["## Failure causes", "", "No plan failed.", ""]
    rows = [_row([_cell(cause), str(count)]) for cause, count in causes.items()]
    return ["## Failure causes", "", *_table_head(["Cause", "Plans"]), *rows, ""]


def _plots(plots: Sequence[str]) -> Lines:
    if not plots:
        return []
    lines = ["## Plots", ""]
    for plot in plots:
        lines += [f"![{Path(plot).stem.replace('_', ' ')}]({plot})", ""]
    return lines


def _failed_plans(report: EvalReport) -> Lines:
    """Each plan that did not succeed, with its reason unless the report leaves row text out."""
    failed = [row for row in report.plans if row.status != "succeeded"]
    if not failed:
        return []
    header = ["Row", "Difficulty", "Status", "Cause", "Solver"] + ([] if report.redacted else ["Reason"])
    lines = ["## Plans that did not succeed", "", *_table_head(header)]
    for plan in failed:
        cells = [_cell(plan.row_id), plan.difficulty, plan.status, _cell(plan.failure_cause), _cell(plan.solver or "")]
        if not report.redacted:
            text = " ".join((plan.reason or "").split())
            cells.append(_cell(text[:160] + ("..." if len(text) > 160 else "")))
        lines.append(_row(cells))
    return lines + [""]
