"""Controller stage benchmark: motional verification of one controller on the whole case library (goal < 1 s)
and the per-plan final-trajectory simulation, with and without bubblewrap; then the case libraries
themselves: generating one (cold, per robot and map) and verifying the reference controller on it,
next to the hand-written file library of the built-in robot.

    .venv/bin/python bench/controller_bench.py [--repeat 7]

Prints two tables and writes bench/results/controller_bench.json. Rows: the bundled reference controller
(passes every case) next to tests' wrong controllers (a sign error in w; one ignoring deadlines), so
failing verification, which also builds explanations, is measured side by side with passing. The
library rows run without bubblewrap (the same sandbox for every library).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.controller import (
    BUNDLED_CASES_FOLDER,
    CaseMap,
    SandboxCase,
    SandboxSettings,
    bubblewrap_available,
    drive_plan,
    generate_case_library,
    load_case_file,
    load_case_library,
    motional_verification,
    run_in_sandbox,
    simulate,
)
from app.controller.case_generator import _generated
from app.robot import RobotKinematics, reference_code
from app.domain import Pose, TimedWaypoint
from app.scenarios import load_scenario

CONTROLLERS = ROOT / "tests" / "controller" / "controllers"
PLAN_STL = (
    "eventually[0, 2.5] always[0, 1] in(LivingRoom) and eventually[3, 7] in(Kitchen) and "
    "eventually[8, 14] in(Bedroom) and eventually[15, 20] in(MasterBedroom) and always not in(DiningRoom)"
)
PLAN = [(3.5, 4.5, 1.5), (3.5, 4.5, 2.5), (0.5, 1.0, 5.0), (4.5, 1.5, 7.0), (7.5, 1.0, 10.0), (7.5, 1.0, 12.0),
        (6.0, 4.5, 14.5), (8.5, 7.5, 17.5)]


def timed(function, repeat: int) -> tuple[float, float, object]:
    """(median s, min s, last result) over `repeat` calls."""
    times, result = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), min(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "controller_bench.json")
    args = parser.parse_args()

    household = load_scenario("household")
    library = load_case_library(household.robot, scenario=household)
    robot = library.robot
    limits = robot
    steps = sum(round(case.duration / robot.dt) for case in library.cases)
    controllers = {
        "reference": reference_code(),
        "sign_error_w": (CONTROLLERS / "sign_error_w.py").read_text(),
        "ignores_deadlines": (CONTROLLERS / "ignores_deadlines.py").read_text(),
    }
    modes = ["off"] + (["require"] if bubblewrap_available()[0] else [])
    rows = []
    for mode in modes:
        settings = SandboxSettings(bubblewrap=mode)
        motional_verification(controllers["reference"], library, settings)  # warm the caches (library, scenarios)
        for name, code in controllers.items():
            median, best, report = timed(lambda: motional_verification(code, library, settings), args.repeat)
            cases = [SandboxCase(c.name, tuple(c.start), tuple(map(tuple, c.waypoints)), c.duration) for c in library.cases]
            sandbox_median, _, _ = timed(lambda: run_in_sandbox(code, limits, cases, settings), args.repeat)
            rows.append({
                "what": "verify controller on library", "controller": name, "bubblewrap": mode,
                "cases": len(library.cases), "steps": steps, "verdict": report.verdict,
                "passed": report.cases_passed, "median_s": median, "min_s": best,
                "sandbox_median_s": sandbox_median, "host_check_median_s": max(0.0, median - sandbox_median),
            })
        start = household.robot.start
        waypoints = [TimedWaypoint(x=x, y=y, t=t) for x, y, t in PLAN]
        spec = household.spec(PLAN_STL)
        median, best, check = timed(
            lambda: drive_plan(controllers["reference"], robot, start, waypoints, spec, settings), args.repeat
        )
        rows.append({
            "what": "final trajectory of one plan", "controller": "reference", "bubblewrap": mode, "cases": 1,
            "steps": len(check.trajectory) - 1, "verdict": check.verdict, "passed": int(check.verdict == "pass"),
            "median_s": median, "min_s": best, "sandbox_median_s": None, "host_check_median_s": None,
        })
    # The host's own simulation of a plan's controls, without any process: the trusted part alone.
    plan_controls = [(sample.v, sample.w) for sample in check.trajectory[:-1]]
    median, best, _ = timed(lambda: simulate(Pose(x=start.x, y=start.y, theta=start.theta), plan_controls, limits), 50)
    rows.append({
        "what": "host re-simulation of one plan", "controller": "reference", "bubblewrap": "-", "cases": 1,
        "steps": len(plan_controls), "verdict": "-", "passed": None, "median_s": median, "min_s": best,
        "sandbox_median_s": None, "host_check_median_s": None,
    })

    header = f"{'what':32s} {'controller':18s} {'bwrap':7s} {'cases':>5s} {'steps':>6s} {'verdict':7s} {'median ms':>10s} {'min ms':>8s} {'sandbox ms':>10s}"
    print(header)
    print("-" * len(header))
    for row in rows:
        sandbox = f"{row['sandbox_median_s'] * 1000:10.1f}" if row["sandbox_median_s"] is not None else f"{'':>10s}"
        print(
            f"{row['what']:32s} {row['controller']:18s} {row['bubblewrap']:7s} {row['cases']:5d} {row['steps']:6d} "
            f"{row['verdict']:7s} {row['median_s'] * 1000:10.1f} {row['min_s'] * 1000:8.1f} {sandbox}"
        )
    goal = all(row["median_s"] < 1.0 for row in rows if row["what"] == "verify controller on library")
    print(f"\ngoal (verify one controller on the whole library < 1 s): {'met' if goal else 'NOT met'}")

    libraries = library_rows(args.repeat)
    header = f"{'library':20s} {'robot':38s} {'map':11s} {'cases':>5s} {'steps':>6s} {'generate ms':>11s} {'verify ms':>10s} {'total ms':>9s} {'verdict':7s}"
    print("\n" + header)
    print("-" * len(header))
    for row in libraries:
        print(
            f"{row['library']:20s} {row['robot']:38s} {row['map']:11s} {row['cases']:5d} {row['steps']:6d} "
            f"{row['generate_median_s'] * 1000:11.1f} {row['verify_median_s'] * 1000:10.1f} "
            f"{(row['generate_median_s'] + row['verify_median_s']) * 1000:9.1f} {row['verdict']:7s}"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({
        "benchmark": "controller", "repeat": args.repeat, "python": platform.python_version(),
        "machine": platform.machine(), "processor_count": __import__("os").cpu_count(),
        "bubblewrap": bubblewrap_available()[1], "goal_met": goal, "rows": rows, "libraries": libraries,
    }, indent=2))
    print(f"wrote {args.out.relative_to(ROOT)}")


def library_rows(repeat: int) -> list[dict]:
    """Generate (cold: the in-process cache cleared first) and verify the reference controller, per library."""
    settings = SandboxSettings(bubblewrap="off")
    code = reference_code()
    built_in = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)
    invented = [RobotKinematics(dt=0.1, v_max=0.5, w_max=1.0), RobotKinematics(dt=0.1, v_max=1.5, w_max=2.0),
                RobotKinematics(dt=0.1, v_max=4.0, w_max=6.0), RobotKinematics(dt=0.05, v_max=3.0, w_max=5.0),
                RobotKinematics(dt=0.2, v_max=3.0, w_max=5.0)]
    jobs = [("file unicycle.yaml", built_in, None)]
    jobs += [("generated", built_in, name) for name in (None, "household", "chip", "navigation")]
    jobs += [("generated", robot, name) for robot in invented for name in (None, "navigation")]
    rows = []
    for kind, robot, map_name in jobs:
        case_map = CaseMap.of(load_scenario(map_name)) if map_name else None
        if kind == "generated":
            def generate():
                _generated.cache_clear()
                return generate_case_library(robot, case_map)
        else:
            def generate():
                return load_case_file(BUNDLED_CASES_FOLDER / "unicycle.yaml")
        generate_median, _, library = timed(generate, repeat)
        motional_verification(code, library, settings)  # warm: the case formulas are parsed once per case
        verify_median, _, report = timed(lambda: motional_verification(code, library, settings), repeat)
        rows.append({
            "library": kind, "robot": robot.describe(), "map": map_name or "-", "cases": len(library.cases),
            "steps": sum(round(case.duration / robot.dt) for case in library.cases),
            "generate_median_s": generate_median, "verify_median_s": verify_median, "verdict": report.verdict,
        })
    return rows


if __name__ == "__main__":
    main()
