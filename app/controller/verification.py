"""Motional verification: syntax check, then every library case simulated by OUR model and checked in STL.

`motional_verification(code, library)` is the gate a controller must pass (rho >= 0 on every case);
`drive_plan(code, ...)` drives an accepted controller along a plan's timed waypoints and checks the
plan's full timed spec on the trajectory. The trajectories are judged by `app.verification`. Both return reports whose `feedback()` /
`explanation` are written for the LLM: which case, which clause, when and where, which code line.
"""

from __future__ import annotations

import functools
import math
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

from app.controller.cases import CaseLibrary, ControllerCase, RobotKinematics
from app.controller.sandbox import (
    CaseRun,
    ControllerError,
    SandboxCase,
    SandboxRun,
    SandboxSettings,
    run_in_sandbox,
)
from app.controller.simulation import KinematicFlags, simulate
from app.controller.syntax import SyntaxIssue, format_issues, syntax_verification
from app.core.paths import SCENARIOS_DIR
from app.domain import Pose, TimedWaypoint, TrajectorySample
from app.scenarios import load_scenario
from app.stl import DEFAULT_MAX_STEP, Formula, parse
from app.verification import TRAJECTORY_TAIL_S, held_trajectory, trajectory_verification

Verdict = Literal["pass", "fail", "error"]
_FAILED_CASES_SHOWN = 4
_TIME = re.compile(r" at t = [-0-9.e+]+ s")
_EXPLAINED_CLAUSES = 2


@dataclass
class CaseVerdict:
    """One case's outcome. `fail`: the trajectory violates the spec (rho < 0); `error`: no full trajectory."""

    case: str
    verdict: Verdict
    rho: float | None = None
    explanation: str | None = None
    flags: KinematicFlags | None = None
    trajectory: list[TrajectorySample] = field(default_factory=list, repr=False)
    output: str = ""
    reason: str | None = None  # the explanation without the case header (for tables)

    def to_json(self) -> dict[str, Any]:
        return {
            "case": self.case,
            "verdict": self.verdict,
            "rho": _finite_or_text(self.rho),
            "reason": self.reason,
            "explanation": self.explanation,
            "flags": self.flags.model_dump() if self.flags else None,
        }


@dataclass
class MotionalReport:
    """The outcome of motional verification of one controller on one case library."""

    verdict: Verdict
    robot: RobotKinematics
    cases: list[CaseVerdict] = field(default_factory=list)
    syntax_issues: list[SyntaxIssue] = field(default_factory=list)
    load_error: ControllerError | None = None
    isolation: str = ""
    wall_s: float = 0.0

    @property
    def passed(self) -> bool:
        return self.verdict == "pass"

    @property
    def rho(self) -> float | None:
        """The worst case's robustness (None when no case produced a trajectory)."""
        values = [case.rho for case in self.cases if case.rho is not None]
        return min(values) if values else None

    @property
    def cases_passed(self) -> int:
        return sum(case.verdict == "pass" for case in self.cases)

    def summary(self) -> str:
        if self.syntax_issues:
            return f"syntax verification failed ({len(self.syntax_issues)} problem(s))"
        if self.load_error is not None:
            return f"the controller did not load: {self.load_error.describe()}"
        return f"{self.cases_passed}/{len(self.cases)} cases passed"

    def feedback(self) -> str:
        """What went wrong, for the next prompt (empty when everything passed)."""
        if self.syntax_issues:
            return "Syntax verification failed:\n" + format_issues(self.syntax_issues)
        if self.load_error is not None:
            return f"The controller module failed to load: {self.load_error.describe()}"
        failed = [case for case in self.cases if case.verdict != "pass"]
        if not failed:
            return ""
        # The same exception on the same line (at another time) is named once, with the cases it hit.
        same_error: dict[str, list[str]] = {}
        shown: list[CaseVerdict] = []
        rest: list[str] = []
        for case in failed:
            key = _error_key(case)
            if key is not None and key in same_error:
                same_error[key].append(case.case)
            elif len(shown) < _FAILED_CASES_SHOWN:
                shown.append(case)
                if key is not None:
                    same_error[key] = []
            else:
                rest.append(case.case)
        lines = [f"Motional verification failed on {len(failed)} of {len(self.cases)} cases:"]
        for case in shown:
            assert case.explanation is not None  # every case that did not pass is explained (_case_verdict)
            lines.append(case.explanation)
            also = same_error.get(_error_key(case) or "")
            if also:
                lines.append(f"    The same error in {len(also)} more cases: {', '.join(also)}")
        if rest:
            lines.append(f"... and {len(rest)} more failing cases: {', '.join(rest)}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "robot": self.robot.model_dump(mode="json"),
            "summary": self.summary(),
            "rho": _finite_or_text(self.rho),
            "syntax_issues": [str(issue) for issue in self.syntax_issues],
            "load_error": self.load_error.describe() if self.load_error else None,
            "cases": [case.to_json() for case in self.cases],
            "isolation": self.isolation,
            "wall_s": round(self.wall_s, 4),
        }


@dataclass
class TrajectoryCheck:
    """The accepted controller driven along a plan's timed waypoints, checked against the plan's spec.

    `explanation`: the violated clauses (fail) or why there is no full trajectory (error); the
    simulator's clipping is in `flags`, not in the text.
    """

    verdict: Verdict
    trajectory: list[TrajectorySample] = field(default_factory=list)
    rho: float | None = None
    explanation: str | None = None
    flags: KinematicFlags | None = None
    simulate_s: float = 0.0


def motional_verification(
    code: str,
    library: CaseLibrary,
    settings: SandboxSettings = SandboxSettings(),
    max_step: float = DEFAULT_MAX_STEP,
) -> MotionalReport:
    """Syntax verification, then every case of `library` in one sandbox run; `pass` only if all pass."""
    started = time.perf_counter()
    robot = library.robot
    report = MotionalReport(verdict="error", robot=robot)
    report.syntax_issues = syntax_verification(code)
    if report.syntax_issues:
        report.wall_s = time.perf_counter() - started
        return report
    run = run_in_sandbox(code, robot, [_sandbox_case(case) for case in library.cases], settings)
    report.isolation = run.isolation
    report.load_error = run.load_error
    if run.load_error is None:
        report.cases = _case_verdicts(run, library.cases, robot, max_step)
        report.verdict = _overall(report.cases)
    report.wall_s = time.perf_counter() - started
    return report


def drive_plan(
    code: str,
    robot: RobotKinematics,
    start: Pose,
    timed_waypoints: Sequence[TimedWaypoint],
    spec: Formula,
    settings: SandboxSettings = SandboxSettings(),
    max_step: float = DEFAULT_MAX_STEP,
    tail_s: float = TRAJECTORY_TAIL_S,
) -> TrajectoryCheck:
    """Drive `code` along the waypoints from `start` for their last time plus `tail_s`; check `spec` on the
    trajectory held at its final pose as long as `spec` looks (the returned trajectory includes the wait)."""
    started = time.perf_counter()
    waypoints = tuple((p.x, p.y, p.t) for p in timed_waypoints)
    duration = (waypoints[-1][2] if waypoints else 0.0) + tail_s
    case = SandboxCase("plan", (start.x, start.y, start.theta), waypoints, duration)
    run = run_in_sandbox(code, robot, [case], settings)
    if run.load_error is not None:
        return TrajectoryCheck("error", explanation=f"the controller failed to load: {run.load_error.describe()}")
    if not run.cases or run.cases[0].error is not None:
        why = run.cases[0].error.describe() if run.cases and run.cases[0].error else run.stopped
        samples, flags = simulate(start, run.cases[0].controls, robot) if run.cases else ([], None)
        return TrajectoryCheck(
            "error", trajectory=samples, explanation=f"the controller failed on the plan: {why}", flags=flags
        )
    samples, flags = simulate(start, run.cases[0].controls, robot)
    samples = held_trajectory(spec, samples, max_step, robot.dt)
    rho, why = _check(spec, samples, max_step)
    return TrajectoryCheck(
        "pass" if rho >= 0 else "fail", samples, rho, why or None, flags, time.perf_counter() - started
    )


@functools.lru_cache(maxsize=512)
def case_formula(case: ControllerCase) -> Formula:
    """The case's spec, with `in(Name)` resolved through the regions it carries or its scenario's.

    A file case's scenario is a bundled reference scenario (whatever `T3_SCENARIOS_DIR` says). Parsed
    once per case (cases are frozen), so the STL engine's per-formula compilation is reused too.
    """
    if case.regions:
        return parse(case.spec, {region.name: region.formula() for region in case.regions})
    if case.scenario is None:
        return parse(case.spec)
    return parse(case.spec, load_scenario(case.scenario, SCENARIOS_DIR).regions_table())


def _sandbox_case(case: ControllerCase) -> SandboxCase:
    return SandboxCase(case.name, case.start, case.waypoints, case.duration)


def _case_verdicts(run: SandboxRun, cases: Sequence[ControllerCase], robot: RobotKinematics, max_step: float) -> list[CaseVerdict]:
    verdicts = []
    runs = {case_run.name: case_run for case_run in run.cases}
    stopped_reported = False
    for case in cases:
        case_run = runs.get(case.name)
        if case_run is None:
            reason = "not run (the sandbox had stopped)" if stopped_reported else str(run.stopped)
            verdicts.append(
                CaseVerdict(case.name, "error", explanation=f"Case {case.name} ({case.description}): {reason}", reason=reason)
            )
            stopped_reported = True
            continue
        verdicts.append(_case_verdict(case, case_run, robot, max_step))
    return verdicts


def _case_verdict(case: ControllerCase, case_run: CaseRun, robot: RobotKinematics, max_step: float) -> CaseVerdict:
    samples, flags = simulate(case.start_pose, case_run.controls, robot)
    header = f"Case {case.name} ({case.description}; start {_pose_text(case.start)}, waypoints {_points_text(case.waypoints)})"
    if case_run.error is not None:
        printed = f"; it printed: {case_run.output[:300]!r}" if case_run.output else ""
        reason = f"the controller raised {case_run.error.describe()}{printed}"
        return CaseVerdict(
            case.name, "error", explanation=f"{header}: {reason}", flags=flags, trajectory=samples,
            output=case_run.output, reason=reason,
        )
    rho, why = _check(case_formula(case), samples, max_step)
    if rho >= 0:
        return CaseVerdict(case.name, "pass", rho, None, flags, samples, case_run.output)
    reason = why + (f"\ncontrols: {flags.describe()}" if flags.any else "")
    explanation = f"{header}: rho = {rho:.3f}\n" + "\n".join("    " + line for line in reason.splitlines())
    return CaseVerdict(case.name, "fail", rho, explanation, flags, samples, case_run.output, reason)


def _check(formula: Formula, samples: Sequence[TrajectorySample], max_step: float) -> tuple[float, str]:
    """(rho, explanation when rho < 0) of `formula` on the trajectory, densified to `max_step`."""
    verdict = trajectory_verification(formula, samples, max_step, limit=_EXPLAINED_CLAUSES)
    return verdict.rho, verdict.explanation


def _error_key(case: CaseVerdict) -> str | None:
    return _TIME.sub("", case.reason or "") if case.verdict == "error" else None


def _overall(cases: Sequence[CaseVerdict]) -> Verdict:
    if all(case.verdict == "pass" for case in cases):
        return "pass"
    return "error" if any(case.verdict == "error" for case in cases) else "fail"


def _pose_text(pose: Sequence[float]) -> str:
    return "(" + ", ".join(f"{value:g}" for value in pose) + ")"


def _points_text(points: Sequence[Sequence[float]]) -> str:
    return "[" + ", ".join("[" + ", ".join(f"{value:g}" for value in point) + "]" for point in points) + "]"


def _finite_or_text(value: float | None) -> float | str | None:
    if value is None or math.isfinite(value):
        return value
    return "Infinity" if value > 0 else "-Infinity"
