"""Writing a report folder: `report.json`, `report.md` and the PNG plots."""

from pathlib import Path

from app.evaluation._metrics import PlanRecord
from app.evaluation._plots import write_plots
from app.evaluation._markdown import render_markdown
from app.evaluation._report import EvalReport, load_paper_rows, write_report_json


def write_report(report: EvalReport, records: list[PlanRecord], folder: Path) -> list[Path]:
    """Write the report into `folder` (created); returns the files written."""
    folder.mkdir(parents=True, exist_ok=True)
    plots = write_plots(report, records, folder)
    write_report_json(report, folder / "report.json")
    (folder / "report.md").write_text(render_markdown(report, load_paper_rows(), plots), encoding="utf-8")
    return [folder / "report.md", folder / "report.json", *(folder / plot for plot in plots)]
