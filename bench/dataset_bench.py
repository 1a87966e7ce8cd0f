"""`t3 dataset build` at scale: N specs per built-in scenario, what became of them, and what they cost.

Per scenario: examples written per stage, the share of specs left out and why (solver gave up, proved
unsatisfiable, duplicate draw, a stage's verifier refused the answer), wall and CPU seconds per
example (the solve and the example building together, summed over specs, divided by examples written),
and prompt and answer lengths in estimated tokens (3 characters per token; median and p95).

The builds live in bench/out/dataset_<scenario>/ (git-ignored) and are resumable: an interrupted run picks up
where it stopped, and `--report-only` prints the table for what has finished so far.

    .venv/bin/python bench/dataset_bench.py [--scenarios household,navigation,chip] [--specs 1000]
        [--effort 40000] [--concurrency 1] [--report-only] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.dataset import DEFAULT_EFFORT, ScenarioSource, build_dataset, dataset_statistics

RESULTS = Path(__file__).resolve().parent / "results"
BUILDS = Path(__file__).resolve().parent / "out"  # the dataset folders themselves (large, not committed)


def figures(name: str, folder: Path, seed: int, wanted: int) -> dict:
    stats = dataset_statistics(folder, seed)
    examples = max(stats["examples"], 1)
    specs = max(stats["specs"], 1)
    return {
        "scenario": name,
        "specs_wanted": wanted,
        "specs_done": stats["specs"],
        "finished": stats["specs"] >= wanted,
        "specs_solved": stats["specs_solved"],
        "examples": stats["by_stage"],
        "left_out_share": round(1 - stats["specs_solved"] / specs, 4),
        "left_out": stats["left_out"],
        "wall_s_per_example": round(stats["wall_s"] / examples, 4),
        "cpu_s_per_example": round(stats["cpu_s"] / examples, 4),
        "tokens": stats["tokens"],
        "rho": stats["rho"],
        "families": stats["by_family"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenarios", default="household,navigation,chip")
    parser.add_argument("--specs", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--effort", type=int, default=DEFAULT_EFFORT)
    parser.add_argument("--concurrency", type=int, default=1)
    parser.add_argument("--report-only", action="store_true")
    parser.add_argument("--json", type=Path, default=RESULTS / "dataset_bench.json")
    args = parser.parse_args()
    rows = []
    for name in args.scenarios.split(","):
        folder = BUILDS / f"dataset_{name}"
        started = time.perf_counter()
        if not args.report_only:
            build_dataset(ScenarioSource(name=name), args.specs, folder, seed=args.seed,
                          concurrency=args.concurrency, effort=args.effort)
        row = figures(name, folder, args.seed, args.specs)
        row["run_wall_s"] = round(time.perf_counter() - started, 1)
        rows.append(row)
    header = (f"{'scenario':<11} {'specs':>11} {'task':>5} {'time':>5} {'left out':>8}  {'wall/ex s':>9} {'cpu/ex s':>8}  "
              f"{'task prompt tok med/p95':>23} {'task answer':>11} {'time prompt':>11} {'time answer':>11}")
    print(header)
    for row in rows:
        tok = row["tokens"]
        pair = lambda stage, part: (f"{tok[stage][part]['median']:.0f}/{tok[stage][part]['p95']:.0f}"
                                    if stage in tok else "-")
        print(f"{row['scenario']:<11} {row['specs_done']:>5}/{row['specs_wanted']:<5} {row['examples'].get('task', 0):>5} "
              f"{row['examples'].get('time', 0):>5} {row['left_out_share']:>8.1%}  {row['wall_s_per_example']:>9.3f} "
              f"{row['cpu_s_per_example']:>8.3f}  {pair('task', 'prompt'):>23} {pair('task', 'answer'):>11} "
              f"{pair('time', 'prompt'):>11} {pair('time', 'answer'):>11}")
        for why, count in sorted(row["left_out"].items()):
            print(f"{'':<11}   left out: {why}: {count}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"effort": args.effort, "seed": args.seed, "rows": rows}, indent=2) + "\n")
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
