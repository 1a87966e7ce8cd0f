"""Cascade overhead and concurrency, against the scripted OpenAI-compatible server over real HTTP.

1. Non-LLM time per plan on the T3 authors' 150 household dev rows (../shared/data/household_dev.jsonl):
   a zero-latency scripted LLM answers every task and time request; a plan's non-LLM time is its wall
   time minus the time its LLM requests took (HTTP round trips included in the latter). That covers
   spec parsing, prompt rendering, logical and temporal verification, bookkeeping, and the trajectory
   stand-in below. Goal: median under 20 ms.
   The scripted answers are found before timing starts: app.solver's waypoints and times where it
   answers (when the package is present), else a heuristic (the first order of the formula's room
   centres that passes logical verification; times at 2 m/s). Plans whose answers are refused go round
   the feedback loops (3 task tries): they are timed like the rest, and the success rate is reported.
2. 200 plans in flight in one process with 1 s simulated latency per LLM call, each plan needing 2
   calls (task, time): the sequential-call bound is 2 s; the goal is close to it, not 200 x. The
   scripted LLM runs in a process of its own, as a remote endpoint would: its CPU is not the planner's.
   Three bursts on one client (median reported; the first opens every connection), each followed by
   the reference: the same chained LLM calls with no cascade around them. What remains above the bound
   is the planner's CPU: the plans move in lockstep, so each wave of 200 replies is handled one after
   another on the event loop before the next wave of requests is out.

The trajectory stage here follows the timed path exactly (sampled at the robot's dt) and verifies it on
the spec: the controller stage's own cost is measured by its benchmark, not here.

3. Prompt tokens per stage (median per request and per plan, history and retries included; the scripted
   server counts characters / 4): the cost of reasoning, worked examples and conversation history.
   `--before results.json` prints a run on earlier code beside them (run this script there with
   `--skip-concurrency --out ...`).

    .venv/bin/python bench/cascade_bench.py [--rows N] [--plans N] [--latency S] [--rounds N]
                                            [--skip-concurrency] [--before PATH] [--out PATH]
"""

from __future__ import annotations

import argparse
import asyncio
import functools
import itertools
import json
import math
import multiprocessing
import os
import re
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DIR = REPO_ROOT.parent / "shared"

from app.cascade import run_plan
from app.cascade._llm_planners import WaypointsAnswer
from app.composition import make_planners
from app.contracts import AttemptRecorder, MemorySink, PlanContext, TrajectoryResult
from app.domain import Attempt, Budgets, PlanRequest, TrajectorySample, Waypoint
from app.llm import LlmClient, ModelSettings
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.scenarios import load_scenario
from app.stl import Signal, explain, robustness
from app.verification import logical_spec, logical_verification, path_points

DEV_SET = SHARED_DIR / "data" / "household_dev.jsonl"
RESULTS = REPO_ROOT / "bench" / "results" / "cascade_bench.json"
CONCURRENCY_SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"
CONCURRENCY_ANSWERS = {"task": '{"waypoints": [[3.5, 4.5], [0.5, 1.0]]}', "time": '{"times": [3.0, 7.0]}'}
_BOX = re.compile(
    r"(not\s*\(\s*)?\(?\s*x > ([\d.]+) and x < ([\d.]+) and y > ([\d.]+) and y < ([\d.]+)\s*\)?"
)
_LEG = re.compile(r"(?:leg of|drive) ([\d.]+) m")
_SPEC_LINE = re.compile(r"^Specification: (.*)$", re.MULTILINE)
_REFUSED = re.compile(r"^- Refused answer \(time\)", re.MULTILINE)
_SPEED = 2.0
_SEARCH_S = 0.5


class StageSettings:
    configured = True

    def __init__(self, base_url: str) -> None:
        self.settings = ModelSettings(
            base_url=base_url, model="scripted", timeout_s=30, max_retries=0, backoff_s=0.001
        )

    def for_stage(self, stage: str, model_override: str | None = None) -> ModelSettings:
        return self.settings


class FollowPathStage:
    """Follows the timed path exactly at the robot's dt and verifies the samples (a stand-in controller)."""

    async def run(self, context: PlanContext, timed_waypoints, **controller_choice) -> TrajectoryResult:
        dt = float(context.scenario.robot.dt)
        knots = np.array([(0.0, context.start.x, context.start.y)] + [(p.t, p.x, p.y) for p in timed_waypoints])
        times = np.arange(0.0, knots[-1, 0] + dt / 2, dt)
        xs, ys = np.interp(times, knots[:, 0], knots[:, 1]), np.interp(times, knots[:, 0], knots[:, 2])
        signal = Signal.from_samples(times, xs, ys)
        rho = float(robustness(context.spec, signal))
        explanation = explain(context.spec, signal).text if rho < 0 else None
        samples = [TrajectorySample(t=float(t), x=float(x), y=float(y), theta=0.0) for t, x, y in zip(times, xs, ys)]
        await context.sink.record(Attempt(stage="trajectory", index=0, backend="reference", verdict=(
            "pass" if rho >= 0 else "fail"), rho=rho, explanation=explanation))
        return TrajectoryResult(passed=rho >= 0, trajectory=samples, rho=rho, explanation=explanation)


def _box_centres(stl: str) -> list[list[float]]:
    """Centres of the boxes the formula mentions un-negated, in order of first appearance."""
    points: list[list[float]] = []
    for match in _BOX.finditer(stl):
        if match.group(1):
            continue
        x0, x1, y0, y1 = map(float, match.groups()[1:])
        centre = [(x0 + x1) / 2, (y0 + y1) / 2]
        if centre not in points:
            points.append(centre)
    return points


def scripted_waypoints(scenario, stl: str) -> list[list[float]]:
    """The answer the scripted LLM gives: the first order of the formula's room centres (and, for
    conditionals, of their subsets) that passes logical verification; else the first-appearance order.
    Found before timing starts; at most `_SEARCH_S` seconds per row."""
    centres = _box_centres(stl) or [[1.0, 3.0]]
    try:
        formula = logical_spec(scenario.spec(stl))
    except Exception:  # an unparseable row is refused by run_plan before any LLM call
        return centres
    deadline = time.perf_counter() + _SEARCH_S
    for size in range(len(centres), 0, -1):
        for order in itertools.permutations(centres, size):
            waypoints = [Waypoint(x=x, y=y) for x, y in order]
            if logical_verification(formula, scenario, scenario.robot.start, waypoints).passed:
                return [list(point) for point in order]
            if time.perf_counter() > deadline:
                return centres
    return centres


def _solver_answers(scenario, stl: str) -> tuple[list[list[float]], list[float]] | None:
    """Waypoints and times from app.solver (found before timing starts), or None without an answer."""
    try:
        from app.solver import solver_planners
    except ImportError:
        return None
    try:
        spec = scenario.spec(stl)
    except Exception:  # an unparseable row is refused by run_plan before any LLM call
        return None
    context = PlanContext(
        scenario=scenario, instruction=None, stl=stl, spec=spec, start=scenario.robot.start, budgets=Budgets(),
        sink=AttemptRecorder(MemorySink()),
    )

    async def solve() -> tuple[list[list[float]], list[float]] | None:
        task_planner, time_planner = solver_planners()
        task = await task_planner.plan_waypoints(context, [])
        if not task.output:
            return None
        waypoints = [Waypoint(x=x, y=y) for x, y in path_points(scenario.robot.start, task.output)[1:]]
        timed = await time_planner.plan_times(context, waypoints, [])
        if not timed.output:
            return None
        return [[p.x, p.y] for p in waypoints], [p.t for p in timed.output]

    return asyncio.run(solve())


def scripted_answers(scenario, rows: list[dict[str, Any]]) -> tuple[dict[str, dict[str, str]], str]:
    """Per STL: the task and time replies of the scripted LLM, and where they came from."""
    answers, sources = {}, set()
    for row in rows:
        solved = _solver_answers(scenario, row["STL"])
        if solved is not None:
            waypoints, times = solved
            sources.add("app.solver")
        else:
            waypoints, times = scripted_waypoints(scenario, row["STL"]), None
            sources.add("heuristic")
        answers[row["STL"]] = {"task": json.dumps({"waypoints": waypoints}),
                               "time": None if times is None else json.dumps({"times": times})}
    return answers, " + ".join(sorted(sources))


def responder_for(answers: dict[str, dict[str, str]], latency_s: float):
    def respond(body: dict[str, Any]) -> ScriptedReply:
        messages = body["messages"]
        text = next(m["content"] for m in messages if m["role"] == "user")  # the stage's first prompt
        # a retry: a conversation (since issue 13) or refusals folded into the one user message (before)
        retry = len(messages) > 2 or bool(_REFUSED.search(messages[-1]["content"]))
        spec = _SPEC_LINE.search(text)
        answer = answers.get(spec.group(1)) if spec else None
        if answer is None:
            raise LookupError("no scripted answer for this request")
        if "You are the time planner" not in text:
            return ScriptedReply(content=answer["task"], delay_s=latency_s)
        if answer["time"] is not None and not retry:
            return ScriptedReply(content=answer["time"], delay_s=latency_s)
        total, times = 0.0, []
        for leg in _LEG.findall(text):
            total += max(float(leg) / _SPEED, 0.5)
            times.append(round(total, 2))
        return ScriptedReply(content=json.dumps({"times": times}), delay_s=latency_s)

    return respond


async def one_plan(client, settings, scenario, stl: str, stage) -> dict[str, Any]:
    sink = MemorySink()
    started = time.perf_counter()
    outcome = await run_plan(
        PlanRequest(scenario="household", stl=stl, backend="llm", budgets=Budgets(restarts=0)),
        scenario=scenario, planners=make_planners("llm"), trajectory_stage=stage, sink=sink, llm_client=client,
        llm_settings=settings,
    )
    wall = time.perf_counter() - started
    llm = sum(call.latency_s for attempt in sink.attempts for call in attempt.calls)
    per_request: dict[str, list[float]] = {}
    for attempt in sink.attempts:
        for call in attempt.calls:
            per_request.setdefault(attempt.stage, []).append(call.prompt_tokens)
    return {"status": outcome.status, "wall_s": wall, "llm_s": llm, "calls": outcome.llm_calls,
            "attempts": outcome.attempts, "reason": outcome.reason, "prompt_tokens": per_request}


def _prompt_tokens_by_stage(results: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per stage: the median prompt tokens of one request (the scripted server counts characters / 4)
    and of all that stage's requests in one plan (history and retries included)."""
    stages = sorted({stage for r in results for stage in r["prompt_tokens"]})
    return {
        stage: {
            "median_per_request": statistics.median(t for r in results for t in r["prompt_tokens"].get(stage, [])),
            "median_per_plan": statistics.median(
                sum(r["prompt_tokens"][stage]) for r in results if stage in r["prompt_tokens"]
            ),
        }
        for stage in stages
    }


async def dev_rows_overhead(rows: list[dict[str, Any]], answers: dict[str, dict[str, str]], source: str) -> dict[str, Any]:
    scenario = load_scenario("household")
    stage = FollowPathStage()
    results = []
    with ScriptedLlmServer(responder=responder_for(answers, 0.0)) as server:
        settings = StageSettings(server.base_url)
        async with LlmClient() as client:
            await one_plan(client, settings, scenario, rows[0]["STL"], stage)  # warm-up: imports, connection
            for row in rows:
                results.append(await one_plan(client, settings, scenario, row["STL"], stage))
    unparsed = [r for r in results if r["attempts"] == 0]
    results = [r for r in results if r["attempts"] > 0]
    overhead_ms = sorted((r["wall_s"] - r["llm_s"]) * 1000 for r in results)
    per_attempt = sorted((r["wall_s"] - r["llm_s"]) * 1000 / r["attempts"] for r in results)
    succeeded_ms = [(r["wall_s"] - r["llm_s"]) * 1000 for r in results if r["status"] == "succeeded"]
    return {
        "rows": len(rows),
        "answers_from": source,
        "median_non_llm_ms_succeeded": statistics.median(succeeded_ms) if succeeded_ms else None,
        "refused_before_planning": len(unparsed),
        "refusal_reasons": sorted({r["reason"].splitlines()[0] for r in unparsed}),
        "succeeded": sum(r["status"] == "succeeded" for r in results),
        "median_non_llm_ms": statistics.median(overhead_ms),
        "p95_non_llm_ms": overhead_ms[min(len(overhead_ms) - 1, math.ceil(0.95 * len(overhead_ms)) - 1)],
        "max_non_llm_ms": overhead_ms[-1],
        "median_non_llm_ms_per_attempt": statistics.median(per_attempt),
        "median_attempts": statistics.median(r["attempts"] for r in results),
        "median_llm_round_trip_ms": statistics.median(r["llm_s"] * 1000 / max(1, r["calls"]) for r in results),
        "goal_median_ms": 20.0,
        "prompt_tokens_by_stage": _prompt_tokens_by_stage(results),
    }


def _concurrency_reply(body: dict[str, Any], latency_s: float) -> ScriptedReply:
    stage = "time" if "You are the time planner" in body["messages"][-1]["content"] else "task"
    return ScriptedReply(content=CONCURRENCY_ANSWERS[stage], delay_s=latency_s)


def _serve(latency_s: float, urls: multiprocessing.Queue, stop: multiprocessing.Event) -> None:
    """The scripted LLM in its own process, as a remote endpoint would be: its CPU is not ours."""
    with ScriptedLlmServer(responder=functools.partial(_concurrency_reply, latency_s=latency_s)) as server:
        urls.put(server.base_url)
        stop.wait()


async def _raw_client_chains(
    client: LlmClient, settings: StageSettings, plans: int, calls_per_plan: int
) -> tuple[float, float]:
    """The reference: the same number of chained LLM requests with no cascade around them (wall s, CPU s)."""
    messages = [{"role": "system", "content": "s" * 200}, {"role": "user", "content": "You are the task planner " + "u" * 4000}]
    model = settings.for_stage("task")

    async def chain() -> None:
        for _ in range(calls_per_plan):
            await client.request(messages, model, WaypointsAnswer)

    started, cpu = time.perf_counter(), time.process_time()
    await asyncio.gather(*(chain() for _ in range(plans)))
    return time.perf_counter() - started, time.process_time() - cpu


async def _plans_in_flight(client, settings, scenario, stage, plans: int) -> tuple[float, float, list[dict[str, Any]]]:
    """All plans at once: (wall s, this process's CPU s, per-plan results)."""
    started, cpu = time.perf_counter(), time.process_time()
    results = await asyncio.gather(
        *(one_plan(client, settings, scenario, CONCURRENCY_SPEC, stage) for _ in range(plans))
    )
    return time.perf_counter() - started, time.process_time() - cpu, results


async def concurrency(plans: int, latency_s: float, rounds: int) -> dict[str, Any]:
    """`rounds` bursts of `plans` plans on one client, each followed by the no-cascade reference burst.

    The first burst opens every connection (a planner process that just started); later ones reuse them.
    """
    scenario = load_scenario("household")
    stage = FollowPathStage()
    context = multiprocessing.get_context("fork")
    urls, stop = context.Queue(), context.Event()
    server = context.Process(target=_serve, args=(latency_s, urls, stop), daemon=True)
    server.start()
    walls, cpus, raw_walls, raw_cpus, results = [], [], [], [], []
    try:
        settings = StageSettings(urls.get(timeout=30))
        async with LlmClient() as client:
            for _ in range(rounds):
                wall, cpu, results = await _plans_in_flight(client, settings, scenario, stage, plans)
                calls_per_plan = max(r["calls"] for r in results)
                walls.append(wall)
                cpus.append(cpu)
                raw_wall, raw_cpu = await _raw_client_chains(client, settings, plans, calls_per_plan)
                raw_walls.append(raw_wall)
                raw_cpus.append(raw_cpu)
    finally:
        stop.set()
        server.join(timeout=10)
    bound = calls_per_plan * latency_s
    wall = statistics.median(walls)
    return {
        "plans": plans,
        "latency_s": latency_s,
        "rounds": rounds,
        "succeeded": sum(r["status"] == "succeeded" for r in results),
        "calls_per_plan": calls_per_plan,
        "sequential_call_bound_s": bound,
        "wall_s": wall,
        "wall_over_bound": wall / bound,
        "first_round_wall_s": walls[0],
        "round_walls_s": walls,
        "planner_cpu_s": statistics.median(cpus),
        "serial_would_take_s": plans * bound,
        "raw_client_wall_s": statistics.median(raw_walls),
        "raw_client_round_walls_s": raw_walls,
        "raw_client_cpu_s": statistics.median(raw_cpus),
        "median_non_llm_ms": statistics.median((r["wall_s"] - r["llm_s"]) * 1000 for r in results),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rows", type=int, default=150, help="dev rows to plan (default all 150)")
    parser.add_argument("--plans", type=int, default=200, help="plans in flight for the concurrency run")
    parser.add_argument("--latency", type=float, default=1.0, help="simulated seconds per LLM call")
    parser.add_argument("--rounds", type=int, default=3, help="bursts of plans in flight (the median is reported)")
    parser.add_argument("--skip-concurrency", action="store_true", help="measure the dev-row overhead only")
    parser.add_argument("--before", type=Path, help="a results JSON of this bench on earlier code: its prompt "
                        "tokens per stage are printed beside these and kept in the results as `before`")
    parser.add_argument("--out", type=Path, default=RESULTS, help=f"results JSON (default {RESULTS.relative_to(REPO_ROOT)})")
    args = parser.parse_args()

    # Timings are only comparable on a quiet machine: the load average is kept beside them.
    report: dict[str, Any] = {"bench": "cascade", "python": sys.version.split()[0], "cpus": os.cpu_count(),
                              "load_average_at_start": os.getloadavg()[0]}
    if DEV_SET.exists():
        rows = [json.loads(line) for line in DEV_SET.read_text().splitlines() if line.strip()][: args.rows]
        answers, source = scripted_answers(load_scenario("household"), rows)
        report["overhead"] = asyncio.run(dev_rows_overhead(rows, answers, source))
    else:
        report["overhead"] = {"skipped": f"{DEV_SET} is absent (the authors' dev set lives in ../shared)"}
    report["load_average_after_overhead"] = os.getloadavg()[0]
    if not args.skip_concurrency:
        report["concurrency"] = asyncio.run(concurrency(args.plans, args.latency, args.rounds))
    if args.before is not None:
        before = json.loads(args.before.read_text())
        report["before"] = {"from": str(args.before), **{
            key: before["overhead"].get(key) for key in ("median_non_llm_ms", "prompt_tokens_by_stage", "succeeded")
        }}

    overhead, conc = report["overhead"], report.get("concurrency")
    print(f"{'measure':<52} {'value':>12}")
    print("-" * 65)
    if "skipped" in overhead:
        print(f"{'non-LLM time per plan':<52} {'skipped':>12}  ({overhead['skipped']})")
    else:
        print(f"{'scripted answers from':<52} {overhead['answers_from']:>12}")
        print(f"{'dev rows (refused: STL does not parse)':<52} {overhead['rows']:>6} ({overhead['refused_before_planning']:>3})")
        print(f"{'dev rows planned (succeeded)':<52} {overhead['rows'] - overhead['refused_before_planning']:>6} "
              f"({overhead['succeeded']:>3})")
        print(f"{'median attempts per plan':<52} {overhead['median_attempts']:>12g}")
        print(f"{'non-LLM ms per plan: median (goal < 20)':<52} {overhead['median_non_llm_ms']:>12.2f}")
        if overhead["median_non_llm_ms_succeeded"] is not None:
            print(f"{'non-LLM ms per plan: median of the succeeded ones':<52} "
                  f"{overhead['median_non_llm_ms_succeeded']:>12.2f}")
        print(f"{'non-LLM ms per plan: p95':<52} {overhead['p95_non_llm_ms']:>12.2f}")
        print(f"{'non-LLM ms per plan: max':<52} {overhead['max_non_llm_ms']:>12.2f}")
        print(f"{'non-LLM ms per attempt: median':<52} {overhead['median_non_llm_ms_per_attempt']:>12.2f}")
        print(f"{'LLM round trip ms (zero-latency server): median':<52} {overhead['median_llm_round_trip_ms']:>12.2f}")
        before_tokens = (report.get("before") or {}).get("prompt_tokens_by_stage") or {}
        print(f"\n{'prompt tokens (chars / 4), median':<36} {'request':>9} {'before':>9} {'per plan':>9} {'before':>9}")
        for stage, now in overhead["prompt_tokens_by_stage"].items():
            then = before_tokens.get(stage, {})
            print(f"{stage:<36} {now['median_per_request']:>9.0f} {then.get('median_per_request', float('nan')):>9.0f} "
                  f"{now['median_per_plan']:>9.0f} {then.get('median_per_plan', float('nan')):>9.0f}")
        if report.get("before"):
            print(f"{'non-LLM ms per plan: median, before':<52} {report['before']['median_non_llm_ms']:>12.2f}")
        print()
    if conc is None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"\nwrote {args.out}")
        return
    print(f"{'plans in flight (succeeded)':<52} {conc['plans']:>6} ({conc['succeeded']:>3})")
    print(f"{'sequential-call bound s (calls x latency)':<52} {conc['sequential_call_bound_s']:>12.2f}")
    print(f"{'wall s for all plans: median of ' + str(conc['rounds']) + ' bursts':<52} {conc['wall_s']:>12.2f}")
    print(f"{'wall s for all plans: first burst (new connections)':<52} {conc['first_round_wall_s']:>12.2f}")
    print(f"{'wall / bound (1.0 is ideal; serial would be ' + str(conc['plans']) + ')':<52} {conc['wall_over_bound']:>12.2f}")
    print(f"{'planner process CPU s per burst: median':<52} {conc['planner_cpu_s']:>12.2f}")
    print(f"{'reference: same chained LLM calls, no cascade, wall s':<52} {conc['raw_client_wall_s']:>12.2f}")
    print(f"{'reference: its CPU s':<52} {conc['raw_client_cpu_s']:>12.2f}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
