"""The LLM-free solver on the household dev rows and our own instruction sets, checked end to end.

For every row: parse the spec (instruction STL and the scenario's standing rules), `solve` it with the
acceptance the solver's task stage uses (logical verification + tracking by the reference controller),
then run the *final trajectory check* the cascade runs: app.controller's `drive_plan` of
the reference controller in the sandbox (dt 0.1, v_max 3, w_max 5, from the scenario's start). A row
succeeds only when that final trajectory has rho >= 0. Time per row is the solver's wall time (the
final check is timed apart). Failures are listed by cause.

Sets: `dev` = ../shared/data/household_dev.jsonl (150 rows, field `STL`, read in place, never copied:
its results keep row ids and numbers, no formula text);
`chip`, `navigation`, `household` = scenarios/instructions/<name>.jsonl (field `stl`).

    .venv/bin/python bench/solver_bench.py [--sets dev,chip,navigation,household] [--budget 10] [--limit N]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.controller import drive_plan  # noqa: E402
from app.core.paths import REPO_ROOT, SHARED_DIR  # noqa: E402
from app.scenarios import load_instructions, load_scenario  # noqa: E402
from app.solver import solve, stage_acceptance  # noqa: E402
from app.robot import reference_code  # noqa: E402
from app.stl import StlError  # noqa: E402
from app.verification import trajectory_step  # noqa: E402

DEV_SET = SHARED_DIR / "data" / "household_dev.jsonl"
RESULTS = REPO_ROOT / "bench" / "results" / "solver_bench.json"
TARGETS = {"dev": 0.95, "chip": 0.90, "navigation": 0.90, "household": 0.90}


def rows_of(name: str) -> tuple[str, list[tuple[str, str]]]:
    """(scenario name, [(row id, stl)])."""
    if name == "dev":
        if not DEV_SET.exists():
            raise SystemExit(f"{DEV_SET} is absent: the dev set lives in ../shared")
        rows = [json.loads(line) for line in DEV_SET.read_text().splitlines() if line.strip()]
        return "household", [(r["id"], r["STL"]) for r in rows]
    return name, [(row.id, row.stl) for row in load_instructions(name)]


def run_row(scenario, stl: str, budget: float) -> dict:
    try:
        spec = scenario.spec(stl)
    except StlError as exc:
        return {"status": "parse_error", "cause": "parse error", "reason": str(exc).splitlines()[0], "time_s": 0.0}
    start = scenario.robot.start
    started = time.perf_counter()
    result = solve(spec, scenario, budget, start=start, accept=stage_acceptance(spec, scenario, start))
    elapsed = time.perf_counter() - started
    row = {
        "status": result.status, "time_s": round(elapsed, 4), "rho_timed": result.rho,
        "rho_tracked": result.tracked_rho, "reason": result.reason,
        "evaluations": result.stats.get("evaluations"), "visits": result.stats.get("visits"),
    }
    if not result.solved:
        row["cause"] = "proved unsatisfiable" if result.status == "unsatisfiable" else "gave up at the budget"
        return row
    check_started = time.perf_counter()
    check = drive_plan(
        reference_code(), scenario.robot.kinematics(), start, result.timed_waypoints, spec,
        max_step=trajectory_step(scenario),
    )
    row["final_check_s"] = round(time.perf_counter() - check_started, 4)
    row["rho_final"] = check.rho
    row["success"] = check.verdict == "pass" and check.rho is not None and check.rho >= 0
    if not row["success"]:
        row["cause"] = f"final trajectory check failed ({check.verdict})"
        row["reason"] = check.explanation
    return row


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    index = min(len(ordered) - 1, max(0, int(round(q * (len(ordered) - 1)))))
    return ordered[index]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", default="dev,chip,navigation,household")
    parser.add_argument("--budget", type=float, default=10.0, help="solver budget per row, seconds")
    parser.add_argument("--limit", type=int, default=None, help="first N rows of each set")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args()

    report = {
        "machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()},
        "budget_s": args.budget,
        "success_definition": "final simulated trajectory (reference controller, sandboxed) has rho >= 0",
        "sets": {},
    }
    print(f"{'set':<11} {'rows':>4} {'success':>8} {'rate':>6} {'target':>6} {'median s':>9} {'p95 s':>7} {'max s':>7}")
    for name in args.sets.split(","):
        scenario_name, rows = rows_of(name)
        scenario = load_scenario(scenario_name)
        rows = rows[: args.limit] if args.limit else rows
        results = []
        for row_id, stl in rows:
            outcome = run_row(scenario, stl, args.budget)
            outcome["id"] = row_id
            if name == "dev":  # the authors' rows stay in ../shared: no formula text in our results
                outcome.pop("reason", None)
            else:
                outcome["stl"] = stl
            results.append(outcome)
        times = [r["time_s"] for r in results]
        successes = sum(bool(r.get("success")) for r in results)
        causes: dict[str, list[str]] = {}
        for r in results:
            if not r.get("success"):
                causes.setdefault(r["cause"], []).append(r["id"])
        summary = {
            "scenario": scenario_name, "rows": len(results), "successes": successes,
            "success_rate": successes / len(results) if results else 0.0, "target": TARGETS.get(name),
            "median_s": statistics.median(times) if times else None, "p95_s": percentile(times, 0.95),
            "max_s": max(times) if times else None, "failures_by_cause": causes, "rows_detail": results,
        }
        report["sets"][name] = summary
        print(
            f"{name:<11} {len(results):>4} {successes:>8} {summary['success_rate']:>6.1%} "
            f"{(TARGETS.get(name) or 0):>6.0%} {summary['median_s']:>9.3f} {summary['p95_s']:>7.3f} {summary['max_s']:>7.2f}"
        )
        for cause, ids in causes.items():
            print(f"    {cause}: {len(ids)}  {', '.join(ids)}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1, default=str) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
