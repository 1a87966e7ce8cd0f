"""Issue 24's goals, before and after in one sitting: each bench runs on the `--before` checkout, then on this
one, pair by pair, with the load average taken beside every figure (the machine may be shared).

- `GET /plans/{id}` median against a bare FastAPI app serving the same bytes (goal: within 2x), and plans/s
  with 50 clients polling `GET /plans/{id}` every 0.25 s against none (goal: at least 0.7x), through
  `t3 serve` with its default workers: `bench/read_bench.py --source CHECKOUT --polling-clients 50` of this
  checkout (its client and bare app for both);
- CPU per README plan, the median of `--readme` plans after a warm-up, split by stage: each checkout's own
  `bench/plan_cpu_bench.py` (its code in-process);
- quiet throughput, README plans/s with two worker processes (goal: 10 plans/s on a 2-core machine):
  `bench/plan_cpu_bench.py --throughput N` of each checkout, on SQLite (`t3 serve --workers 2`) and, with
  `--postgres-url`, on PostgreSQL (`t3 serve --workers 0` and two `t3 worker`).

Each checkout runs with `PYTHONPATH` set to it, on this interpreter (its environment must hold both
checkouts' dependencies). Prints the table; writes JSON (default bench/results/issue24_bench.json) with
every run's own JSON inside.

    .venv/bin/python bench/issue24_bench.py --before /path/to/main-checkout
        [--postgres-url postgresql+psycopg://postgres@127.0.0.1:5432/test] [--plans 100] [--readme 21] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "issue24_bench.json"


def _run(source: Path, script: Path, arguments: list[str], out: Path) -> dict:
    """`script` with `arguments` and `--out out`, importing the code of `source`; its JSON, and the load around it."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    before = os.getloadavg()
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, str(script), *arguments, "--out", str(out)], cwd=source, env=env, capture_output=True, text=True,
    )
    if done.returncode != 0:
        raise RuntimeError(f"{script.name} {' '.join(arguments)} on {source} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return {
        "result": json.loads(out.read_text()), "printed": done.stdout, "wall_s": round(time.monotonic() - started, 1),
        "load_before": before, "load_after": os.getloadavg(),
    }


def reads(source: Path, label: str, plans: int, work: Path) -> dict:
    run = _run(source, ROOT / "bench" / "read_bench.py",
               ["--source", str(source), "--label", label, "--polling-clients", "50", "--plans", str(plans)],
               work / f"read-{label}.json")
    result = run["result"]["runs"][label]
    quiet, polled = result["throughput"][0], result["throughput"][1]
    return {
        "get_plan_t3_ms": result["reads"]["GET /plans/{id}"]["t3"]["median_ms"],
        "get_plan_bare_ms": result["reads"]["GET /plans/{id}"]["bare"]["median_ms"],
        "get_plan_ratio": result["reads"]["GET /plans/{id}"]["ratio"],
        "get_plan_cpu_ratio": result["reads"]["GET /plans/{id}"]["cpu_ratio"],
        "quiet_plans_per_s": quiet["plans_per_s"], "polled_plans_per_s": polled["plans_per_s"],
        "polled_ratio": round(polled["plans_per_s"] / quiet["plans_per_s"], 2),
        "long_polled_plans_per_s": result["throughput"][2]["plans_per_s"] if len(result["throughput"]) > 2 else None,
        "load": [run["load_before"], run["load_after"]], "run": run,
    }


def plan_cpu(source: Path, label: str, readme: int, work: Path) -> dict:
    run = _run(source, source / "bench" / "plan_cpu_bench.py", ["--readme", str(readme), "--step", "1000"],
               work / f"cpu-{label}.json")
    row = next(row for row in run["result"]["table"] if row["group"] == "readme")
    return {"cpu_ms": round(row["median_total_cpu_ms"], 1), "wall_ms": round(row["median_wall_ms"], 1),
            "split_ms": {name: round(value, 1) for name, value in row["mean_cpu_ms"].items()},
            "load": [run["load_before"], run["load_after"]], "run": run}


def throughput(source: Path, label: str, plans: int, postgres_url: str | None, work: Path) -> dict:
    arguments = ["--throughput", str(plans)] + (["--postgres-url", postgres_url] if postgres_url else [])
    run = _run(source, source / "bench" / "plan_cpu_bench.py", arguments, work / f"throughput-{label}.json")
    rows = {row["setup"].split(",")[0]: row for row in run["result"]["throughput"]}
    return {name: {"plans_per_s": row["plans_per_s"], "load": [row["load_average_before"], row["load_average_after"]]}
            for name, row in rows.items()} | {"run": run}


def _load(pair: list) -> str:
    return f"{pair[0][0]:.1f}-{pair[1][0]:.1f}"


def print_table(result: dict) -> None:
    before, after = result["before"], result["after"]
    rows = [
        ("GET /plans/{id} p50, t3 / bare FastAPI", "within 2x",
         lambda r: f"{r['reads']['get_plan_t3_ms']:.2f} / {r['reads']['get_plan_bare_ms']:.2f} ms, "
                   f"{r['reads']['get_plan_ratio']:.2f}x", lambda r: _load(r["reads"]["load"])),
        ("plans/s with 50 pollers / with none", ">= 0.7x",
         lambda r: f"{r['reads']['polled_plans_per_s']} / {r['reads']['quiet_plans_per_s']}, {r['reads']['polled_ratio']:.2f}x",
         lambda r: _load(r["reads"]["load"])),
        ("CPU per README plan (p50)", "",
         lambda r: f"{r['cpu']['cpu_ms']:.1f} ms", lambda r: _load(r["cpu"]["load"])),
    ]
    for setup in ("sqlite", "postgres"):
        if setup in after["throughput"]:
            rows.append((
                f"quiet throughput, {setup}, 2 workers", ">= 10 plans/s",
                lambda r, s=setup: f"{r['throughput'][s]['plans_per_s']} plans/s",
                lambda r, s=setup: _load(r["throughput"][s]["load"]),
            ))
    print(f"{'measure':<42}{'goal':<16}{'before':<34}{'load':<10}{'after':<34}{'load':<10}")
    for name, goal, figure, load in rows:
        print(f"{name:<42}{goal:<16}{figure(before):<34}{load(before):<10}{figure(after):<34}{load(after):<10}")
    print(f"before: {result['before_source']} ({result['before_commit']}); after: {result['after_source']} "
          f"({result['after_commit']}); {os.cpu_count()} CPUs; load averages: 1-minute, at the start and end of each bench")


def _commit(source: Path) -> str:
    return subprocess.run(["git", "-C", str(source), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True, help="the checkout to compare with (e.g. main's HEAD)")
    parser.add_argument("--postgres-url", help="also the PostgreSQL throughput, in a database made for the run")
    parser.add_argument("--plans", type=int, default=100, help="plans per throughput figure")
    parser.add_argument("--readme", type=int, default=21, help="README plans for the CPU figure (the first warms up)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    sources = {"before": args.before.resolve(), "after": ROOT}
    result: dict = {f"{name}_source": str(path) for name, path in sources.items()}
    result |= {f"{name}_commit": _commit(path) for name, path in sources.items()}
    with tempfile.TemporaryDirectory(prefix="t3-issue24-") as folder:
        work = Path(folder)
        figures: dict[str, dict] = {name: {} for name in sources}
        for name, path in sources.items():
            figures[name]["cpu"] = plan_cpu(path, name, args.readme, work)
        for name, path in sources.items():
            figures[name]["throughput"] = throughput(path, name, args.plans, args.postgres_url, work)
        for name, path in sources.items():
            figures[name]["reads"] = reads(path, name, args.plans, work)
    result |= figures
    print_table(result)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
