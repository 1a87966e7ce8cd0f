"""Evaluation: `t3 eval` (datasets through the service path, the paper's metrics, reports with plots)
and `t3 export-sft` (verified answers as a LLaMA-Factory dataset for distillation).

    dataset = load_dataset(Path("scenarios/instructions/chip.jsonl"))
    outcome = await run_eval(db, eval_settings(Settings()), dataset.rows, EvalConfig(run="chip-solver", ...))
    records, unfinished = collect_records(db, dataset.rows, outcome.plan_ids)
    report = build_report(records, ...); write_report(report, records, Path("out"))
"""

from app.evaluation._compare import Comparison, compare_reports, print_comparison
from app.evaluation._dataset import (
    DIFFICULTY_HEURISTIC,
    Dataset,
    DatasetError,
    EvalRow,
    derived_difficulty,
    derived_difficulty_note,
    load_dataset,
)
from app.evaluation._metrics import GroupMetrics, PlanRecord, PlanRow, StageMetrics, failure_cause, is_reference_fallback
from app.evaluation._output import write_report
from app.evaluation._report import (
    EvalReport,
    PaperRows,
    ReportError,
    build_report,
    load_paper_rows,
    load_report,
)
from app.evaluation._markdown import render_markdown
from app.evaluation._run import (
    EvalConfig,
    EvalError,
    EvalOutcome,
    Progress,
    collect_records,
    default_run_name,
    eval_settings,
    idempotency_key,
    run_eval,
)
from app.evaluation._sft import (
    NothingToExport, SftError, SftExample, SftExport, SftFilter, dataset_info, export_sft,
)

__all__ = [
    "DIFFICULTY_HEURISTIC",
    "Comparison",
    "Dataset",
    "DatasetError",
    "EvalConfig",
    "EvalError",
    "EvalOutcome",
    "EvalReport",
    "EvalRow",
    "GroupMetrics",
    "NothingToExport",
    "PaperRows",
    "PlanRecord",
    "PlanRow",
    "Progress",
    "ReportError",
    "SftError",
    "SftExample",
    "SftExport",
    "SftFilter",
    "StageMetrics",
    "build_report",
    "collect_records",
    "compare_reports",
    "dataset_info",
    "default_run_name",
    "derived_difficulty",
    "derived_difficulty_note",
    "eval_settings",
    "export_sft",
    "failure_cause",
    "idempotency_key",
    "is_reference_fallback",
    "load_dataset",
    "load_paper_rows",
    "load_report",
    "print_comparison",
    "render_markdown",
    "run_eval",
    "write_report",
]
