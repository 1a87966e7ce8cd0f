"""The LLM-free solver on maps it was not built for: success rate and time per map.

Every map is a scenario file with a spec file beside it (`<map>.yaml`, `<map>.jsonl` with `id` and
`stl` per row). Each row runs exactly as in bench/solver_bench.py (`run_row`): `solve` with the task
stage's acceptance (logical verification + tracking by the reference controller), then the final
trajectory check, app.controller's sandboxed `drive_plan` of the reference controller for the map's
own robot; a row succeeds only when that trajectory has rho >= 0.

Sets: `heldout` = tests/solver/maps (warehouse, office, field: the held-out maps, never tuned on);
`tuning` = bench/data/solver_tuning_maps (what the solver was tuned on). Effort is the budget, the
wall clock only a safety cap.

    .venv/bin/python bench/solver_maps_bench.py [--sets heldout,tuning] [--effort 150000] [--limit N]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from app.scenarios import load_scenario_file
from app.solver import DEFAULT_EFFORT
from solver_bench import digest, percentile, run_row

SETS = {"heldout": ROOT / "tests" / "solver" / "maps", "tuning": ROOT / "bench" / "data" / "solver_tuning_maps"}
RESULTS = ROOT / "bench" / "results" / "solver_maps_bench.json"


def maps_of(folder: Path) -> list[tuple[Path, list[dict]]]:
    found = []
    for scenario_file in sorted(folder.glob("*.yaml")):
        specs = scenario_file.with_suffix(".jsonl")
        rows = [json.loads(line) for line in specs.read_text().splitlines() if line.strip()]
        found.append((scenario_file, rows))
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", default="heldout")
    parser.add_argument("--effort", type=int, default=DEFAULT_EFFORT, help="solver effort budget per row (units)")
    parser.add_argument("--wall-cap", type=float, default=120.0, help="wall-clock safety cap per row, seconds")
    parser.add_argument("--limit", type=int, default=None, help="first N rows of each map")
    parser.add_argument("--only", default=None, help="comma-separated map names to run")
    parser.add_argument("--json", type=Path, default=RESULTS)
    args = parser.parse_args()
    report = {
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "effort": args.effort, "wall_cap_s": args.wall_cap, "load_average_at_start": os.getloadavg(),
        "success_definition": "final simulated trajectory (reference controller, sandboxed, the map's robot) has rho >= 0",
        "maps": {},
    }
    print(f"{'set':<8} {'map':<10} {'robot':<38} {'rows':>4} {'success':>7} {'rate':>6} {'unsat':>5} "
          f"{'median s':>8} {'max s':>6} {'effort med/max':>15}  digest")
    for set_name in args.sets.split(","):
        for scenario_file, rows in maps_of(SETS[set_name]):
            scenario = load_scenario_file(scenario_file)
            if args.only and scenario.name not in args.only.split(","):
                continue
            rows = rows[: args.limit] if args.limit else rows
            results = []
            for row in rows:
                outcome = run_row(scenario, row["stl"], args.effort, args.wall_cap)
                outcome.update(id=row["id"], stl=row["stl"])
                results.append(outcome)
            times = [r["time_s"] for r in results]
            efforts = [r.get("effort_used") or 0 for r in results]
            successes = sum(bool(r.get("success")) for r in results)
            causes: dict[str, list[str]] = {}
            for r in results:
                if not r.get("success"):
                    causes.setdefault(r["cause"], []).append(r["id"])
            robot = scenario.robot
            summary = {
                "set": set_name, "file": str(scenario_file.relative_to(ROOT)), "rows": len(results),
                "robot": robot.describe(), "successes": successes,
                "success_rate": successes / len(results) if results else 0.0,
                "unsatisfiable": sum(r["status"] == "unsatisfiable" for r in results),
                "median_s": statistics.median(times) if times else None, "p95_s": percentile(times, 0.95),
                "max_s": max(times) if times else None,
                "effort_median": statistics.median(efforts) if efforts else None,
                "effort_max": max(efforts) if efforts else None, "digest": digest(results),
                "failures_by_cause": causes, "rows_detail": results,
            }
            report["maps"][f"{set_name}/{scenario.name}"] = summary
            print(
                f"{set_name:<8} {scenario.name:<10} {robot.describe()[9:-1]:<38} {len(results):>4} {successes:>7} "
                f"{summary['success_rate']:>6.1%} {summary['unsatisfiable']:>5} {summary['median_s']:>8.2f} "
                f"{summary['max_s']:>6.1f} {summary['effort_median']:>7.0f}/{summary['effort_max']:<7}  {summary['digest']}",
                flush=True,
            )
            for cause, ids in causes.items():
                print(f"    {cause}: {len(ids)}  {', '.join(ids)}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=1, default=str) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
