"""STL engine vs rtamt on the authors' 150 household dev specs (`STL` field), side by side.

Evaluation time per spec (parse excluded on both sides) at 300 and 3000 samples of a random walk
sampled every 0.1 s, and our parse time. rtamt runs in a worker process with a per-spec time cap, so
its pathological bounded-until specs are recorded as "timeout > CAP s" instead of stalling the run.

    .venv/bin/python bench/stl_bench.py [--cap 20] [--sizes 300 3000] [--out bench/results/stl_bench.json]
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SHARED_DIR = ROOT.parent / "shared"

from app.stl import Signal, StlSyntaxError, parse, robustness
from app.stl._robustness import program_of

DEV_SET = SHARED_DIR / "data" / "household_dev.jsonl"
PERIOD = 0.1


def random_walk(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed + n)
    xy = np.clip(5.0 + np.cumsum(rng.normal(0.0, 0.3, size=(n, 2)), axis=0), 0.0, 10.0)
    return np.arange(n) * PERIOD, xy[:, 0], xy[:, 1]


def _rtamt_worker(connection) -> None:
    import rtamt

    logging.disable(logging.WARNING)
    cache: dict[int, dict] = {}
    while True:
        job = connection.recv()
        if job is None:
            return
        text, n = job
        if n not in cache:
            t, x, y = random_walk(n)
            cache[n] = {"time": t.tolist(), "x": x.tolist(), "y": y.tolist()}
        try:
            spec = rtamt.StlDiscreteTimeSpecification()
            spec.declare_var("x", "float")
            spec.declare_var("y", "float")
            spec.set_sampling_period(PERIOD, "s", 0.01)
            spec.spec = text
            spec.parse()
        except Exception as error:  # rtamt raises assorted types
            connection.send(("unparsed", type(error).__name__))
            continue
        try:
            start = time.perf_counter()
            result = spec.evaluate(cache[n])
            elapsed = time.perf_counter() - start
            connection.send(("ok", elapsed, float(result[0][1])))
        except Exception as error:
            connection.send(("failed", type(error).__name__))


class RtamtRunner:
    """One rtamt worker process; a spec that runs past the cap is killed and the worker restarted."""

    def __init__(self, cap_s: float) -> None:
        self.cap_s = cap_s
        self.context = mp.get_context("spawn")
        self._start()

    def _start(self) -> None:
        self.connection, child = self.context.Pipe()
        self.process = self.context.Process(target=_rtamt_worker, args=(child,), daemon=True)
        self.process.start()

    def evaluate(self, text: str, n: int):
        self.connection.send((text, n))
        if self.connection.poll(self.cap_s + 30.0 if n == 0 else self.cap_s):
            return self.connection.recv()
        self.process.kill()
        self.process.join()
        self._start()
        return ("timeout",)

    def close(self) -> None:
        self.connection.send(None)
        self.process.join(timeout=5)


def time_ours(formula, signal: Signal) -> float:
    """Seconds per evaluation: the best of 3 loops of at least 20 ms each (as timeit does)."""
    robustness(formula, signal)  # compiles the formula's program once (a parse-time cost, reported apart)
    repeats = 1
    while True:
        start = time.perf_counter()
        for _ in range(repeats):
            robustness(formula, signal)
        if time.perf_counter() - start > 0.02:
            break
        repeats *= 4
    loops = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeats):
            robustness(formula, signal)
        loops.append((time.perf_counter() - start) / repeats)
    return min(loops)


def parse_time(text: str) -> tuple[float, float]:
    """(parse, parse + compile) seconds: the median of several fresh parses."""
    parses, compiles = [], []
    for _ in range(7):
        start = time.perf_counter()
        formula = parse(text)
        middle = time.perf_counter()
        program_of(formula)  # build the evaluation plan
        parses.append(middle - start)
        compiles.append(time.perf_counter() - start)
    return statistics.median(parses), statistics.median(compiles)


def summary(values: list[float]) -> dict:
    array = np.asarray(values)
    return {"median": float(np.median(array)), "p95": float(np.percentile(array, 95)), "worst": float(array.max())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cap", type=float, default=20.0, help="seconds allowed to rtamt per spec")
    parser.add_argument("--sizes", type=int, nargs="+", default=[300, 3000])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "stl_bench.json")
    parser.add_argument("--limit", type=int, default=None, help="only the first N specs (quick runs)")
    args = parser.parse_args()
    if not DEV_SET.exists():
        sys.exit(f"{DEV_SET} is absent: the authors' dev set lives in ../shared")
    rows = [json.loads(line) for line in DEV_SET.read_text().splitlines() if line.strip()][: args.limit]

    specs, unparsed_ours = [], []
    for row in rows:
        try:
            specs.append((row["id"], row["STL"], parse(row["STL"])))
        except StlSyntaxError as error:
            unparsed_ours.append({"id": row["id"], "error": error.message})
    parse_s = [parse_time(text) for _, text, _ in specs]

    runner = RtamtRunner(args.cap)
    results = {"sizes": {}, "per_spec": {}}
    for n in args.sizes:
        signal = Signal.from_samples(*random_walk(n))
        ours_times, rtamt_times, ratios, skipped, timeouts, mismatches = [], [], [], [], [], []
        for spec_id, text, formula in specs:
            ours = time_ours(formula, signal)
            answer = runner.evaluate(text, n)
            entry = {"ours_s": ours}
            if answer[0] == "ok":
                _, elapsed, rho = answer
                ours_rho = robustness(formula, signal)
                if not (ours_rho == rho or abs(ours_rho - rho) <= 1e-9):
                    mismatches.append(spec_id)
                entry["rtamt_s"] = elapsed
                ours_times.append(ours)
                rtamt_times.append(elapsed)
                ratios.append(elapsed / ours)
            elif answer[0] == "timeout":
                entry["rtamt_s"] = f"timeout > {args.cap:g} s"
                timeouts.append((spec_id, ours))
            else:
                entry["rtamt"] = f"{answer[0]}: {answer[1]}"
                skipped.append(spec_id)
            results["per_spec"].setdefault(spec_id, {})[str(n)] = entry
        worst_rtamt = max(range(len(rtamt_times)), key=rtamt_times.__getitem__)
        worst_ids = [sid for sid, _, _ in specs if isinstance(results["per_spec"][sid][str(n)].get("rtamt_s"), float)]
        results["sizes"][str(n)] = {
            "samples": n,
            "specs_compared": len(ours_times),
            "ours_ms": {k: v * 1e3 for k, v in summary(ours_times + [o for _, o in timeouts]).items()},
            "rtamt_ms": {k: v * 1e3 for k, v in summary(rtamt_times).items()},
            "speedup_of_medians": statistics.median(rtamt_times) / statistics.median(ours_times),
            "speedup_median_per_spec": statistics.median(ratios),
            "worst_rtamt_spec": worst_ids[worst_rtamt],
            "speedup_on_worst_rtamt_spec": max(ratios[worst_rtamt], 0.0),
            "rtamt_timeouts": [
                {"id": sid, "ours_ms": o * 1e3, "speedup_at_least": args.cap / o} for sid, o in timeouts
            ],
            "rtamt_unusable": skipped,
            "rho_mismatches": mismatches,
        }
    runner.close()
    results["parse_ms"] = {k: v * 1e3 for k, v in summary([p for p, _ in parse_s]).items()}
    results["parse_and_compile_ms"] = {k: v * 1e3 for k, v in summary([c for _, c in parse_s]).items()}
    results["ours_unparsed"] = unparsed_ours
    results["setup"] = {
        "period_s": PERIOD,
        "signal": "clipped random walk in [0, 10]^2",
        "rtamt_cap_s": args.cap,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": mp.cpu_count(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print_table(results)
    print(f"\nwritten to {args.out}")


def print_table(results: dict) -> None:
    print(f"{'samples':>8} {'specs':>5} | {'ours ms median / p95 / worst':>30} | {'rtamt ms median / p95 / worst':>32} | "
          f"{'x median':>8} {'x worst':>8} | rtamt timeouts")
    for size in results["sizes"].values():
        ours, ref = size["ours_ms"], size["rtamt_ms"]
        timeouts = ", ".join(f"{t['id']} (>= {t['speedup_at_least']:.0f}x)" for t in size["rtamt_timeouts"]) or "none"
        print(
            f"{size['samples']:>8} {size['specs_compared']:>5} | {ours['median']:>8.3f} / {ours['p95']:>7.3f} / {ours['worst']:>7.3f} | "
            f"{ref['median']:>9.2f} / {ref['p95']:>8.2f} / {ref['worst']:>9.1f} | {size['speedup_of_medians']:>7.0f}x "
            f"{size['speedup_on_worst_rtamt_spec']:>7.0f}x | {timeouts}"
        )
    p, c = results["parse_ms"], results["parse_and_compile_ms"]
    print(f"our parse: median {p['median']:.3f} ms, p95 {p['p95']:.3f} ms (with compile: median {c['median']:.3f} ms)")


if __name__ == "__main__":
    main()
