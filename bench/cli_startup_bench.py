"""How long `t3` takes to start: `t3 --help`, `t3 verify` on a 300-sample trajectory and `t3 scenarios`.

Each command runs as a fresh process (`python -m app ...`), several times per tree, and the table shows
min / median / max wall seconds. Give trees to compare side by side in one run, e.g. this checkout and a
worktree of an older commit (`git worktree add /tmp/before <commit>`): each runs with its folder first on
PYTHONPATH and the same interpreter, so only our code differs.

    python bench/cli_startup_bench.py --tree after=. --tree before=/tmp/before [--runs 7]

Writes bench/results/cli_startup_bench.json.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "cli_startup_bench.json"
FORMULA = "eventually[0,30](in(Kitchen)) and always(not in(LivingRoom))"


def trajectory_file(folder: Path, samples: int = 300) -> Path:
    """A 300-sample trajectory (dt 0.1 s) from the household start into the Kitchen."""
    path = folder / "trajectory.json"
    rows = [[1.0 + 3.0 * i / (samples - 1), 3.0 + 3.0 * i / (samples - 1), round(0.1 * i, 6)] for i in range(samples)]
    path.write_text(json.dumps(rows))
    return path


def time_command(tree: Path, arguments: list[str], runs: int) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    times = []
    for _ in range(runs):
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "app", *arguments], cwd=tree, env=env, capture_output=True,
                              text=True, timeout=120)
        times.append(time.perf_counter() - started)
        if done.returncode not in (0, 1):  # verify exits 1 on a violated formula; either is a finished run
            raise SystemExit(f"{tree}: t3 {' '.join(arguments)} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", action="append", default=[], metavar="LABEL=PATH",
                        help="a checkout to time (default: after=this checkout)")
    parser.add_argument("--runs", type=int, default=7)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    trees = dict(item.split("=", 1) for item in args.tree) or {"after": str(ROOT)}

    with tempfile.TemporaryDirectory() as folder:
        trajectory = trajectory_file(Path(folder))
        commands = {
            "t3 --help": ["--help"],
            "t3 verify (300 samples)": ["verify", "--stl", FORMULA, "--trajectory", str(trajectory),
                                        "--scenario", "household"],
            "t3 scenarios": ["scenarios"],
        }
        results = []
        for label, tree in trees.items():
            for name, arguments in commands.items():
                times = time_command(Path(tree).resolve(), arguments, args.runs)
                results.append({"tree": label, "command": name, "runs": args.runs, "min_s": min(times),
                                "median_s": statistics.median(times), "max_s": max(times)})

    print(f"{'tree':<8} {'command':<26} {'min s':>7} {'median s':>9} {'max s':>7}")
    for row in results:
        print(f"{row['tree']:<8} {row['command']:<26} {row['min_s']:>7.3f} {row['median_s']:>9.3f} {row['max_s']:>7.3f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"cores": os.cpu_count(), "results": results}, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
