"""`t3 eval --compare A.json B.json`: what changed between two reports."""

from dataclasses import dataclass

from app.evaluation._report import DIFFICULTY_ORDER, EvalReport


@dataclass(frozen=True)
class MetricChange:
    name: str
    before: float | None
    after: float | None
    kind: str  # "rate" (shown in percent), "number" or "seconds"

    @property
    def delta(self) -> float | None:
        if self.before is None or self.after is None:
            return None
        return self.after - self.before


@dataclass(frozen=True)
class RowChange:
    row_id: str
    before: str  # status, or "absent"
    after: str


@dataclass(frozen=True)
class Comparison:
    a: EvalReport
    b: EvalReport
    metrics: list[MetricChange]
    rows: list[RowChange]
    same_dataset: bool


def compare_reports(a: EvalReport, b: EvalReport) -> Comparison:
    metrics = [
        MetricChange("success rate", a.overall.success_rate, b.overall.success_rate, "rate"),
    ]
    for name in DIFFICULTY_ORDER:
        if name in a.by_difficulty or name in b.by_difficulty:
            before, after = a.by_difficulty.get(name), b.by_difficulty.get(name)
            metrics.append(MetricChange(
                f"success rate ({name})", before.success_rate if before else None,
                after.success_rate if after else None, "rate",
            ))
    metrics += [
        MetricChange("avg LLM calls / instruction", a.overall.avg_llm_calls, b.overall.avg_llm_calls, "number"),
        MetricChange("avg time / LLM call", a.overall.avg_time_per_call_s, b.overall.avg_time_per_call_s, "seconds"),
        MetricChange("avg tokens / instruction", a.overall.avg_tokens, b.overall.avg_tokens, "number"),
        MetricChange("avg wall / plan", a.overall.avg_wall_s, b.overall.avg_wall_s, "seconds"),
    ]
    for stage in dict.fromkeys([*a.stages, *b.stages]):
        stage_before, stage_after = a.stages.get(stage), b.stages.get(stage)
        metrics.append(MetricChange(
            f"first-try pass ({stage})", stage_before.first_try_rate if stage_before else None,
            stage_after.first_try_rate if stage_after else None, "rate",
        ))
    for cause in dict.fromkeys([*a.failure_causes, *b.failure_causes]):
        metrics.append(MetricChange(
            f"failures: {cause}", a.failure_causes.get(cause, 0), b.failure_causes.get(cause, 0), "number"
        ))
    status_a = {row.row_id: row.status for row in a.plans}
    status_b = {row.row_id: row.status for row in b.plans}
    rows = [
        RowChange(row_id, status_a.get(row_id, "absent"), status_b.get(row_id, "absent"))
        for row_id in sorted(set(status_a) | set(status_b))
        if status_a.get(row_id) != status_b.get(row_id)
    ]
    return Comparison(a, b, metrics, rows, same_dataset=a.dataset_sha256 == b.dataset_sha256)


def _value(value: float | None, kind: str) -> str:
    if value is None:
        return "–"
    if kind == "rate":
        return f"{100 * value:.1f} %"
    if kind == "seconds":
        return f"{value:.3f} s"
    return f"{value:.2f}" if isinstance(value, float) and not value.is_integer() else f"{value:g}"


def _delta(change: MetricChange) -> str:
    delta = change.delta
    if delta is None:
        return ""
    if change.kind == "rate":
        return f"{100 * delta:+.1f} pp"
    if change.kind == "seconds":
        return f"{delta:+.3f} s"
    return f"{delta:+.2f}" if not float(delta).is_integer() else f"{delta:+g}"


def print_comparison(comparison: Comparison, console) -> None:
    from rich.table import Table

    a, b = comparison.a, comparison.b
    console.print(f"A: {a.run} ({a.backend or 'default'}{', ' + a.model if a.model else ''}), "
                  f"{a.rows_evaluated} rows of {a.dataset}", markup=False, highlight=False)
    console.print(f"B: {b.run} ({b.backend or 'default'}{', ' + b.model if b.model else ''}), "
                  f"{b.rows_evaluated} rows of {b.dataset}", markup=False, highlight=False)
    if not comparison.same_dataset:
        console.print("[yellow]the two reports were made on different datasets (sha256 differs)[/yellow]")
    table = Table(title="B - A")
    for column in ("metric", "A", "B", "change"):
        table.add_column(column, justify="left" if column == "metric" else "right")
    for change in comparison.metrics:
        table.add_row(change.name, _value(change.before, change.kind), _value(change.after, change.kind),
                      _delta(change))
    console.print(table)
    if comparison.rows:
        rows = Table(title=f"{len(comparison.rows)} rows changed status")
        for column in ("row", "A", "B"):
            rows.add_column(column)
        for row in comparison.rows:
            rows.add_row(row.row_id, row.before, row.after)
        console.print(rows)
    else:
        console.print("no row changed status")
