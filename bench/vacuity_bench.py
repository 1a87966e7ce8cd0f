"""Re-judge the succeeded plans of an evaluation database on the held final state (issue 17).

A plan that succeeded under the finite-trace rule may have met a window that lies past the end of its
trajectory vacuously (`always[10,15] ...` over an empty window is +inf). This reads every succeeded
plan of the given `t3 eval` databases, rebuilds the judged signal of its stored trajectory
(`app.verification.trajectory_signal`) and compares the finite-trace robustness with the robustness
on the robot held at its final pose (`app.verification.judged_robustness`). A success is *vacuous*
when the held value is negative. Prints a table per run and writes JSON (row ids and numbers only).

    .venv/bin/python bench/vacuity_bench.py sqlite:////path/to/eval/t3.sqlite [...]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO_ROOT = Path(__file__).resolve().parents[1]

from sqlalchemy import select

from app.domain import PlanOutcome, TrajectorySample
from app.evaluation._run import EVAL_KEY_PREFIX
from app.scenarios import load_scenario
from app.stl import robustness
from app.storage import Database, Plan
from app.verification import judged_robustness, trajectory_signal, trajectory_step

RESULTS = REPO_ROOT / "bench" / "results" / "vacuity_bench.json"


def rejudge(url: str) -> dict[str, list[dict]]:
    """Per evaluation run: each succeeded plan's row id, finite-trace rho, held rho, trajectory end."""
    db = Database.from_url(url)
    runs: dict[str, list[dict]] = defaultdict(list)
    scenarios = {}
    try:
        with db.read() as session:
            plans = session.scalars(select(Plan).where(Plan.status == "succeeded")).all()
            for plan in plans:
                key = plan.idempotency_key or ""
                run, _, row = key.removeprefix(EVAL_KEY_PREFIX).partition(":")
                outcome = PlanOutcome.model_validate(plan.outcome)
                scenario = scenarios.setdefault(plan.scenario, load_scenario(plan.scenario))
                spec = scenario.spec(outcome.stl or plan.stl)
                samples = [TrajectorySample.model_validate(s) for s in outcome.trajectory or []]
                signal = trajectory_signal(samples, trajectory_step(scenario))
                runs[run].append({
                    "row": row, "finite_rho": float(robustness(spec, signal)),
                    "held_rho": judged_robustness(spec, signal), "trajectory_end_s": samples[-1].t if samples else None,
                })
    finally:
        db.dispose()
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("databases", nargs="+", help="SQLAlchemy URLs of `t3 eval` databases")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    summary = {}
    print(f"{'run':<28} {'succeeded':>9} {'vacuous':>8} {'infinite rho':>12}  vacuous rows")
    for url in args.databases:
        for run, rows in sorted(rejudge(url).items()):
            vacuous = [r for r in rows if r["held_rho"] < 0]
            infinite = [r for r in rows if math.isinf(r["finite_rho"])]
            summary[run] = {"succeeded": len(rows), "vacuous": [r["row"] for r in vacuous],
                            "infinite_rho": [r["row"] for r in infinite], "rows": rows}
            print(f"{run:<28} {len(rows):>9} {len(vacuous):>8} {len(infinite):>12}  "
                  + ", ".join(r["row"] for r in vacuous))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=2, default=str))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
