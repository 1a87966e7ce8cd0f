import math

import pytest

from app.robot import RobotKinematics
from app.verification import densified
from app.controller import simulate
from app.robot import unicycle
from app.domain import Pose

ROBOT = RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0)


def test_advance_integrates_the_unicycle_by_one_euler_step():
    x, y, theta = unicycle.advance(1.0, 2.0, math.pi / 2, 2.0, 1.0, 0.5)
    assert x == pytest.approx(1.0)
    assert y == pytest.approx(3.0)
    assert theta == pytest.approx(math.pi / 2 + 0.5)


def test_simulate_samples_states_with_the_controls_applied_from_them():
    samples, flags = simulate(Pose(x=0, y=0, theta=0), [(1.0, 0.0), (1.0, 2.0), (0.0, 0.0)], ROBOT)
    assert [s.t for s in samples] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert [(s.x, s.y) for s in samples[:3]] == [(0.0, 0.0), pytest.approx((0.1, 0.0)), pytest.approx((0.2, 0.0))]
    assert samples[2].theta == pytest.approx(0.2)
    assert (samples[1].v, samples[1].w) == (1.0, 2.0)
    assert (samples[-1].v, samples[-1].w) == (0.0, 0.0)
    assert not flags.any


def test_simulate_clips_and_flags_requests_beyond_the_limits():
    samples, flags = simulate(Pose(x=0, y=0, theta=0), [(6.0, 0.0), (-4.5, 10.0), (3.0, -5.0)], ROBOT)
    assert samples[1].x == pytest.approx(0.3)  # 6 m/s clipped to 3
    assert (samples[1].v, samples[1].w) == (-3.0, 5.0)
    assert (flags.steps, flags.v_exceeded, flags.w_exceeded) == (3, 2, 1)
    assert flags.worst_v == pytest.approx(2.0)
    assert flags.worst_w == pytest.approx(2.0)
    assert "2/3 steps" in flags.describe()


def test_densified_follows_the_straight_euler_path_between_samples():
    samples, _ = simulate(Pose(x=0, y=0, theta=0), [(3.0, 0.0), (3.0, 0.0)], ROBOT)
    t, x, y = densified(samples, max_step=0.05)
    assert len(t) == 13  # 0.3 m per step split in 6, plus the last sample
    assert t[6] == pytest.approx(0.1)
    assert x[3] == pytest.approx(0.15)
    assert max(b - a for a, b in zip(x, x[1:])) <= 0.05 + 1e-12
    assert set(y) == {0.0}


def test_step_count_covers_the_duration_without_float_noise():
    assert unicycle.step_count(0.3, 0.1) == 3
    assert unicycle.step_count(0.31, 0.1) == 4


def test_sample_times_carry_no_float_noise():
    samples, _ = simulate(Pose(x=0, y=0, theta=0), [(1.0, 0.0)] * 30, ROBOT)
    assert [s.t for s in samples] == [k / 10 for k in range(31)]  # exactly 0.3, not 0.30000000000000004
    assert samples[3].model_dump_json().startswith('{"t":0.3,')
