"""PNG plots of a report (matplotlib, Agg backend: no display needed)."""

from collections import Counter
from pathlib import Path

from app.evaluation._metrics import PlanRecord, call_latencies, calls_of
from app.evaluation._report import EvalReport

PLOT_FILES = (
    "success_by_difficulty.png",
    "calls_per_plan.png",
    "time_per_call.png",
    "wall_time_per_plan.png",
)

LLM_CALL_PLOTS = ("calls_per_plan.png", "time_per_call.png")

_GREEN, _RED, _BLUE = "#2e7d32", "#c62828", "#1565c0"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def write_plots(report: EvalReport, records: list[PlanRecord], folder: Path) -> list[str]:
    """Write the plots into `folder`; returns their file names (relative to `folder`).

    A run without LLM calls (the solver backend) gets no LLM-call plots: they would be empty.
    """
    plt = _pyplot()
    with_calls = any(calls_of(r) for r in records)
    subtitle = f"{report.run} ({report.backend or 'default'} backend{', ' + report.model if report.model else ''})"

    figure, axes = plt.subplots(figsize=(6, 4))
    names = list(report.by_difficulty)
    rates = [100 * (report.by_difficulty[name].success_rate or 0.0) for name in names]
    bars = axes.bar(names, rates, color=_GREEN)
    for bar, name in zip(bars, names):
        group = report.by_difficulty[name]
        axes.annotate(f"{group.succeeded}/{group.rows}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                      ha="center", va="bottom", fontsize=9)
    axes.set_ylim(0, 110)
    axes.set_ylabel("success rate (%)")
    derived = " (derived, not given)" if report.difficulty_source != "given" else ""
    axes.set_title(f"Success by difficulty{derived}\n{subtitle}", fontsize=10)
    _save(plt, figure, folder / PLOT_FILES[0])
    if with_calls:
        _plot_llm_calls(plt, report, records, folder, subtitle)
    _plot_wall_times(plt, records, folder, subtitle)
    return [name for name in PLOT_FILES if with_calls or name not in LLM_CALL_PLOTS]


def _plot_llm_calls(plt, report: EvalReport, records: list[PlanRecord], folder: Path, subtitle: str) -> None:
    figure, axes = plt.subplots(figsize=(6, 4))
    succeeded = Counter(calls_of(r) for r in records if r.status == "succeeded")
    failed = Counter(calls_of(r) for r in records if r.status != "succeeded")
    counts = sorted(set(succeeded) | set(failed)) or [0]
    axes.bar(counts, [succeeded[c] for c in counts], width=0.8, color=_GREEN, label="succeeded")
    axes.bar(counts, [failed[c] for c in counts], width=0.8, bottom=[succeeded[c] for c in counts], color=_RED,
             label="did not succeed")
    axes.set_xlabel("LLM calls per plan")
    axes.set_ylabel("plans")
    axes.set_xticks(counts)
    axes.set_xlim(min(counts) - 1, max(max(counts), min(counts) + 2) + 1)  # a lone count is not one wide slab
    axes.legend()
    axes.set_title(f"LLM calls per plan (mean {report.overall.avg_llm_calls or 0:.2f})\n{subtitle}", fontsize=10)
    _save(plt, figure, folder / PLOT_FILES[1])

    figure, axes = plt.subplots(figsize=(6, 4))
    latencies = call_latencies(records)
    axes.hist(latencies, bins=min(30, max(5, len(latencies) // 3)), color=_BLUE)
    axes.set_xlabel("latency of one LLM call (s)")
    axes.set_ylabel("calls")
    title = f"Time per LLM call (mean {sum(latencies) / len(latencies):.3f} s, {len(latencies)} calls)"
    axes.set_title(f"{title}\n{subtitle}", fontsize=10)
    _save(plt, figure, folder / PLOT_FILES[2])


def _plot_wall_times(plt, records: list[PlanRecord], folder: Path, subtitle: str) -> None:
    figure, axes = plt.subplots(figsize=(6, 4))
    walls = [r.wall_s for r in records if r.wall_s is not None]
    if walls:
        axes.hist(walls, bins=min(30, max(5, len(walls) // 3)), color=_BLUE)
    axes.set_xlabel("wall time per plan (s, claim to finish)")
    axes.set_ylabel("plans")
    axes.set_title(f"Wall time per plan\n{subtitle}", fontsize=10)
    _save(plt, figure, folder / PLOT_FILES[3])


def _save(plt, figure, path: Path) -> None:
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
