"""`next` steps by the robot's dt on every verifier's signal, however finely it is densified."""

import pytest

from app.domain import Pose, TimedWaypoint, TrajectorySample
from app.scenarios import load_scenario
from app.stl import Signal, robustness
from app.verification import (
    temporal_verification,
    trajectory_signal,
    trajectory_step,
    trajectory_verification,
)

STEP_AWAY = "x < 0.1 implies next (x > 0.15)"  # from x = 0, 0.1 s later the robot is at x = 0.2


@pytest.fixture(scope="module")
def household():
    return load_scenario("household")


def straight_at_2_m_s() -> list[TrajectorySample]:
    """East along y = 0 at 2 m/s, one sample every 0.1 s (the robot's dt) for 1 s."""
    return [TrajectorySample(t=round(0.1 * k, 9), x=0.2 * k, y=0.0, theta=0.0, v=2.0, w=0.0) for k in range(11)]


def test_densifying_a_trajectory_keeps_next_at_the_robots_dt(household):
    samples = straight_at_2_m_s()
    formula = household.parse(STEP_AWAY)
    signal = trajectory_signal(samples, trajectory_step(household))
    assert signal.period == pytest.approx(0.025) and signal.base_period == pytest.approx(0.1)
    undensified = Signal.from_samples([s.t for s in samples], [s.x for s in samples], [s.y for s in samples])
    assert float(robustness(formula, undensified)) == pytest.approx(0.05)
    verdict = trajectory_verification(formula, samples, trajectory_step(household))
    assert verdict.passed and verdict.rho == pytest.approx(0.05)  # not -0.10: next is not the 0.025 s sample


@pytest.mark.parametrize(("stl", "rho"), [(STEP_AWAY, 0.05), ("x < 0.1 implies next (x > 0.25)", -0.05)])
def test_temporal_and_trajectory_verification_give_the_same_next_verdict_on_the_same_motion(household, stl, rho):
    formula = household.parse(stl)
    timed = temporal_verification(formula, household, Pose(x=0.0, y=0.0, theta=0.0), [TimedWaypoint(x=2.0, y=0.0, t=1.0)])
    driven = trajectory_verification(formula, straight_at_2_m_s(), trajectory_step(household))
    assert (timed.passed, driven.passed) == (rho >= 0, rho >= 0)
    assert timed.rho == pytest.approx(rho) and driven.rho == pytest.approx(rho)
