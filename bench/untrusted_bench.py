"""What a hostile model answer costs a worker now (issue 21), and what the wire schemas cost the grammar engines.

For each answer (waypoints off the map or legs a picosecond apart, the largest legal answers on the built-in
maps), the time and peak memory (tracemalloc, numpy's buffers included) of the refusal or verdict; then the
median of 7 times xgrammar and llguidance take to compile each wire schema and, beside it, the validation
schema that went on the wire before (no model: a byte vocabulary, so small vocabularies' times). Prints a
table and writes JSON.

    .venv/bin/python bench/untrusted_bench.py
"""

from __future__ import annotations

import json
import sys
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO_ROOT = Path(__file__).resolve().parents[1]

from app.cascade._llm_planners import StlAnswer, TimesAnswer, WaypointsAnswer, off_the_map
from app.domain import TimedWaypoint, Waypoint
from app.llm._structured import wire_schema
from app.scenarios import load_scenario
from app.verification import logical_spec, logical_verification, temporal_verification

RESULTS = REPO_ROOT / "bench" / "results" / "untrusted_bench.json"
SPEC = "eventually in(Kitchen) and always not in(Bedroom)"


def measured(work):
    tracemalloc.start()
    started = time.perf_counter()
    try:
        result = work()
        return result, time.perf_counter() - started, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def answers() -> list[tuple[str, object]]:
    household = load_scenario("household")
    spec = household.spec(SPEC)
    start = household.robot.start
    logical = logical_spec(spec)
    corners = [Waypoint(x=0.01, y=0.01) if i % 2 else Waypoint(x=9.99, y=9.99) for i in range(200)]

    def task(points):
        def check():
            refusal = off_the_map(household, [(p.x, p.y) for p in points])
            return refusal or _verdict_text(logical_verification(logical, household, start, points))
        return check

    def timed(times):
        points = [Waypoint(x=3.5, y=4.5), Waypoint(x=0.5, y=1.0)]
        rows = [TimedWaypoint(x=p.x, y=p.y, t=t) for p, t in zip(points, times)]
        return lambda: _verdict_text(temporal_verification(spec, household, start, rows))

    return [
        ("task: waypoint at [1e12, 5]", task([Waypoint(x=1e12, y=5)])),
        ("task: waypoint at [31e68, 5]", task([Waypoint(x=31e68, y=5)])),
        ("task: 200 waypoints corner to corner (legal)", task(corners)),
        ("time: legs 1e-300 s apart", timed([1e-300, 7.0])),
        ("time: second waypoint at 3,600 s (legal)", timed([3.0, 3600.0])),
    ]


def _verdict_text(verdict) -> str:
    return f"verdict {'pass' if verdict.passed else 'fail'}, rho {verdict.rho:.3g}: {verdict.explanation}"


def _median_s(work, repeats: int = 7) -> float:
    times = sorted(measured(work)[1] for _ in range(repeats))
    return times[repeats // 2]


def compile_times() -> list[dict]:
    import llguidance
    import xgrammar

    class ByteTokenizer:
        eos_token_id, bos_token_id, special_token_ids = 256, None, [256]
        tokens = [bytes([value]) for value in range(256)] + [b"</s>"]

        def __call__(self, text: bytes) -> list[int]:
            return list(text)

    info = xgrammar.TokenizerInfo(encoded_vocab=ByteTokenizer.tokens, stop_token_ids=[256])
    compiler = xgrammar.GrammarCompiler(info, cache_enabled=False)  # each compile timed from scratch
    tokenizer = llguidance.LLTokenizer(llguidance.TokenizerWrapper(ByteTokenizer()))
    rows = []
    for answer_type in (StlAnswer, WaypointsAnswer, TimesAnswer):
        for label, schema in (("wire", wire_schema(answer_type)), ("validation", answer_type.model_json_schema())):
            text = json.dumps(schema)
            xgrammar_s = _median_s(lambda: compiler.compile_json_schema(text))
            llguidance_s = _median_s(lambda: llguidance.LLMatcher(tokenizer, llguidance.LLMatcher.grammar_from_json_schema(text)))
            rows.append({"answer": answer_type.__name__, "schema": label, "xgrammar_s": xgrammar_s, "llguidance_s": llguidance_s})
    return rows


def main() -> None:
    rows = []
    print(f"{'answer':48} {'time ms':>9} {'peak MB':>8}  outcome")
    for label, work in answers():
        outcome, seconds, peak = measured(work)
        rows.append({"answer": label, "seconds": seconds, "peak_bytes": peak, "outcome": outcome})
        print(f"{label:48} {seconds * 1000:9.1f} {peak / 1e6:8.2f}  {outcome[:90]}")
    compiled = compile_times()
    print(f"\n{'answer type':18} {'schema':11} {'xgrammar ms':>12} {'llguidance ms':>14}")
    for row in compiled:
        print(f"{row['answer']:18} {row['schema']:11} {row['xgrammar_s'] * 1000:12.1f} {row['llguidance_s'] * 1000:14.1f}")
    RESULTS.write_text(json.dumps({"answers": rows, "compile": compiled}, indent=2) + "\n")
    print(f"\nwrote {RESULTS.relative_to(REPO_ROOT)}")


if __name__ == "__main__":
    main()
