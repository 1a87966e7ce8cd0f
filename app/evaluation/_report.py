"""The evaluation report: one JSON document (`EvalReport`) and the paper's rows (its Markdown: `_markdown`)."""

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
    dataset_split: str | None = Field(
        None, description="the split evaluated (test, train) of a folder `t3 dataset build` wrote; None for a file"
    )
    scenario: str
    scenario_hash: str | None = Field(
        None, description="sha256 of the scenario's canonical document, as `t3 scenarios validate` prints it"
    )
    scenario_file: str | None = Field(None, description="the user's scenario file evaluated on; None for a built-in")
    scenario_version: int | None = Field(
        None, description="the version of the user's scenario in the evaluation database that the plans ran on"
    )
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
    by_family: dict[str, GroupMetrics] = Field(default_factory=dict, description="rows that name a spec family")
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
    dataset_split: str | None = None,
    scenario_hash: str | None = None,
    scenario_file: str | None = None,
    scenario_version: int | None = None,
) -> EvalReport:
    """The report of the finished plans in `records` (unfinished ones are listed, not measured); `redacted`
    leaves the rows' text out (see `EvalReport.redacted`)."""
    ordered = sorted(records, key=lambda record: record.row_id)
    return EvalReport(
        run=run, dataset=dataset, dataset_sha256=dataset_sha256, dataset_split=dataset_split, scenario=scenario,
        scenario_hash=scenario_hash, scenario_file=scenario_file, scenario_version=scenario_version,
        backend=backend, model=model,
        concurrency=concurrency, created_at=created_at, eval_wall_s=eval_wall_s,
        difficulty_source=difficulty_source, difficulty_note=difficulty_note, redacted=redacted,
        rows_in_dataset=rows_in_dataset,
        rows_evaluated=len(ordered), command=command, unfinished_rows=sorted(unfinished_rows),
        discarded_attempts=sum(record.discarded_attempts for record in ordered),
        overall=group_metrics(ordered),
        by_difficulty=grouped(ordered, "difficulty", DIFFICULTY_ORDER),
        by_scenario=grouped(ordered, "scenario"),
        by_family=grouped([record for record in ordered if record.family is not None], "family"),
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
