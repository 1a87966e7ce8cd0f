"""The replay page marks the violation the verifier reported: both judge the same densified signal."""

from datetime import datetime, timezone

import pytest

from app.domain import Pose, TrajectorySample, Waypoint
from app.scenarios import load_scenario
from app.stl import Signal, explain
from app.verification import (
    logical_spec,
    logical_verification,
    trajectory_signal,
    trajectory_step,
    trajectory_verification,
)
from app.viewer.replay import track_of, violations_of
from app.viewer.source import AttemptRecord, PlanRecord

GOAL2 = "eventually[0,5](in(goal2))"


def wall_crossing() -> list[TrajectorySample]:
    """East at 3 m/s along y = 4 through chip's 0.2 m wall9 (x 5.9..6.1): the samples at t = 0.3 s
    (x = 5.85) and 0.4 s (x = 6.15) lie on either side of it, none inside; then it holds in goal2."""
    xs = [4.95 + 0.3 * k for k in range(8)] + [7.05] * 5
    return [
        TrajectorySample(t=round(0.1 * k, 10), x=x, y=4.0, theta=0.0, v=3.0 if k < 7 else 0.0, w=0.0)
        for k, x in enumerate(xs)
    ]


def test_replay_marks_the_wall_the_verifier_found_between_two_samples():
    chip = load_scenario("chip")
    spec = chip.spec(GOAL2)
    samples = wall_crossing()
    verdict = trajectory_verification(spec, samples, trajectory_step(chip))
    assert not verdict.passed and verdict.check == "trajectory"
    assert "wall9" in verdict.explanation
    undensified = Signal.from_samples([s.t for s in samples], [s.x for s in samples], [s.y for s in samples])
    assert not any("wall" in clause.text for clause in explain(spec, undensified).clauses)  # the samples alone miss it

    attempt = AttemptRecord(
        seq=0, stage="trajectory", verdict="fail", rho=verdict.rho,
        data={"parsed": [s.model_dump() for s in samples], "check": verdict.check},
    )
    plan = PlanRecord(id="p", status="failed", scenario="chip", instruction=None, stl=GOAL2,
                      created_at=datetime.now(timezone.utc))
    track = track_of(attempt, Pose(x=4.95, y=4.0, theta=0.0), chip.robot.v_max)
    violations = violations_of(attempt, track, plan, chip)
    worst = explain(spec, trajectory_signal(samples, trajectory_step(chip))).clauses[0]
    assert violations, "the replay found no violation"
    assert "wall9" in violations[0].label
    assert violations[0].time == pytest.approx(worst.time)
    assert 0.3 < violations[0].time < 0.4 and 5.9 <= violations[0].x <= 6.1



def test_replay_marks_a_window_after_the_trajectory_on_the_robot_held_there():
    """`always[10,15] in(Kitchen)` on a trajectory that ends at 2 s outside the Kitchen: the verifier judges
    the robot standing there, and the page marks that moment, not nothing (a vacuous pass)."""
    household = load_scenario("household")
    spec = household.spec("always[10,15](in(Kitchen))")
    samples = [TrajectorySample(t=round(0.1 * k, 10), x=1.0, y=3.0, theta=0.0, v=0.0, w=0.0) for k in range(21)]
    verdict = trajectory_verification(spec, samples, trajectory_step(household))
    assert not verdict.passed
    attempt = AttemptRecord(seq=0, stage="trajectory", verdict="fail", rho=verdict.rho,
                            data={"parsed": [s.model_dump() for s in samples], "check": "trajectory"})
    plan = PlanRecord(id="p", status="failed", scenario="household", instruction=None, stl="always[10,15](in(Kitchen))",
                      created_at=datetime.now(timezone.utc))
    violations = violations_of(attempt, track_of(attempt, Pose(x=1.0, y=3.0, theta=0.0), 3.0), plan, household)
    assert violations and "Kitchen" in violations[0].label and violations[0].time >= 10


def test_replay_rejudges_an_untimed_attempt_with_the_untimed_formula():
    """The attempt's `check` decides the formula: this path passes the relaxed untimed spec (the Kitchen
    is left before the always window) but fails the authors' bound dropping, which judged it."""
    household = load_scenario("household")
    stl = "eventually[0, 5] in(Kitchen) and always[10, 20] (not in(Kitchen))"
    spec = household.spec(stl)
    waypoints = [Waypoint(x=0.5, y=1.0), Waypoint(x=2.5, y=4.5)]
    start = household.robot.start
    relaxed = logical_verification(logical_spec(spec, "relaxed"), household, start, waypoints, "logical_relaxed")
    untimed = logical_verification(logical_spec(spec, "untimed"), household, start, waypoints, "logical_untimed")
    assert relaxed.passed and not untimed.passed and "Kitchen" in untimed.explanation
    plan = PlanRecord(id="p", status="failed", scenario="household", instruction=None, stl=stl,
                      created_at=datetime.now(timezone.utc))

    def replayed(check):
        attempt = AttemptRecord(seq=0, stage="task", verdict="fail", rho=untimed.rho,
                                data={"parsed": [[p.x, p.y] for p in waypoints], "check": check})
        return violations_of(attempt, track_of(attempt, start, household.robot.v_max), plan, household)

    marked = replayed(untimed.check)
    assert marked and "always (not in(Kitchen))" in marked[0].label and "path point" in marked[0].label
    assert (marked[0].x, marked[0].y) == (0.5, 1.0)
    assert replayed(None) == []  # without the check the replay takes the relaxed check, which passes
