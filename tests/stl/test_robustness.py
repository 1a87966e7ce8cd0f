"""Robustness on small hand-computed traces."""

import math

import numpy as np
import pytest

from app.stl import Signal, parse, robustness, robustness_signal


def trace(x, y=None, period=1.0):
    x = np.asarray(x, dtype=float)
    y = np.zeros_like(x) if y is None else np.asarray(y, dtype=float)
    return Signal.from_samples(np.arange(len(x)) * period, x, y)


def test_robustness_predicates_strict_and_non_strict_agree():
    s = trace([1.0, 3.0])
    assert robustness_signal(parse("x > 2"), s).tolist() == [-1.0, 1.0]
    assert robustness_signal(parse("x >= 2"), s).tolist() == [-1.0, 1.0]
    assert robustness_signal(parse("x < 2"), s).tolist() == [1.0, -1.0]
    assert robustness_signal(parse("2 < x"), s).tolist() == [-1.0, 1.0]
    assert robustness_signal(parse("x + 0.5*y - 1 > 2*x"), trace([1.0], [4.0])).tolist() == [0.0]


def test_robustness_boolean_connectives_hand_computed():
    s = trace([1.0], [-2.0])
    a, b = "x > 0", "y > 0"  # 1 and -2
    assert robustness(parse(f"{a} and {b}"), s) == -2.0
    assert robustness(parse(f"{a} or {b}"), s) == 1.0
    assert robustness(parse(f"not {a}"), s) == -1.0
    assert robustness(parse(f"{a} implies {b}"), s) == -1.0  # max(-1, -2)
    assert robustness(parse(f"{a} iff {b}"), s) == -3.0
    assert robustness(parse(f"{a} xor {b}"), s) == 3.0
    assert robustness(parse("true"), s) == math.inf
    assert robustness(parse("false"), s) == -math.inf


def test_robustness_always_eventually_windows_hand_computed():
    s = trace([0.0, 4.0, 1.0, 3.0, 2.0])
    assert robustness_signal(parse("always (x > 0)"), s).tolist() == [0.0, 1.0, 1.0, 2.0, 2.0]
    assert robustness_signal(parse("eventually (x > 0)"), s).tolist() == [4.0, 4.0, 3.0, 3.0, 2.0]
    # [1, 2]: samples i+1 and i+2, cut at the end; empty past the end: +inf / -inf
    assert robustness_signal(parse("always[1, 2] (x > 0)"), s).tolist() == [1.0, 1.0, 2.0, 2.0, math.inf]
    assert robustness_signal(parse("eventually[1, 2] (x > 0)"), s).tolist() == [4.0, 3.0, 3.0, 2.0, -math.inf]
    assert robustness_signal(parse("eventually[1,] (x > 0)"), s).tolist() == [4.0, 3.0, 3.0, 2.0, -math.inf]
    assert robustness_signal(parse("eventually[1, inf] (x > 0)"), s).tolist() == [4.0, 3.0, 3.0, 2.0, -math.inf]


def test_robustness_bounds_are_seconds_not_samples():
    s = trace([0.0, 4.0, 1.0, 3.0, 2.0], period=0.5)
    # [0, 1] s at 0.5 s covers samples i .. i+2
    assert robustness_signal(parse("eventually[0, 1] (x > 0)"), s).tolist() == [4.0, 4.0, 3.0, 3.0, 2.0]


def test_robustness_until_needs_left_before_not_at_the_moment():
    # left holds at 0 and 1, right holds from 2: satisfied with min(left[0..1], right[2])
    s = trace([5.0, 3.0, -1.0, -1.0], [-1.0, -1.0, 2.0, 9.0])
    assert robustness(parse("x > 0 until y > 0"), s) == 2.0
    # right now is enough, left irrelevant
    assert robustness(parse("x > 100 until y > -10"), s) == 9.0
    # left failing before right holds
    s2 = trace([5.0, -3.0, 1.0], [-1.0, -1.0, 2.0])
    assert robustness(parse("x > 0 until y > 0"), s2) == -1.0
    # bounded: right must come within [0, 1]
    assert robustness(parse("x > 0 until[0, 1] y > 0"), s) == -1.0
    assert robustness(parse("x > 0 until[2, 3] y > 0"), s) == 2.0


def test_robustness_next_is_weak_and_one_base_period():
    s = trace([1.0, 2.0, 3.0], period=0.1)
    assert robustness_signal(parse("next (x > 0)"), s).tolist() == [2.0, 3.0, math.inf]


def test_next_means_the_same_after_densification():
    # a jump of 2 m in one 0.1 s step: densified to 0.5 m, each step becomes 4 samples
    t = np.arange(4) * 0.1
    x, y = [0.0, 2.0, 2.0, 2.0], [0.0] * 4
    base = Signal.from_samples(t, x, y)
    dense = Signal.from_samples(t, x, y, max_step=0.5)
    assert (dense.period, dense.base_period, dense.base_stride) == pytest.approx((0.025, 0.1, 4))
    witness = parse("x < 1 implies next (x > 1.5)")  # the next sample of the base trace is at x = 2
    assert robustness(witness, base) == 0.5
    assert robustness(witness, dense) == 0.5  # not the densified neighbour at x = 0.5
    formula = parse("next (x > 1) and not next next (y > 1)")
    assert robustness_signal(formula, dense)[::4].tolist() == robustness_signal(formula, base).tolist()
    timed = Signal.from_timed_waypoints([(0.0, 0.0, 0.0), (0.1, 2.0, 0.0), (0.3, 2.0, 0.0)], 0.1, max_step=0.5)
    assert timed.base_stride == 4 and robustness(witness, timed) == 0.5


def test_base_period_must_be_a_whole_multiple_of_the_sample_spacing():
    from app.stl import StlSignalError

    assert Signal([0.0, 0.5], {"x": [0, 1]}, 0.5, base_period=1.5).base_stride == 3
    with pytest.raises(StlSignalError, match="whole multiple"):
        Signal([0.0, 0.5], {"x": [0, 1]}, 0.5, base_period=1.2)
    with pytest.raises(StlSignalError, match="positive multiple"):
        Signal([0.0, 0.5], {"x": [0, 1]}, 0.5, base_period=0.25)


def test_robustness_single_sample_trace():
    s = Signal.from_samples([0.0], [1.0], [0.0])
    assert robustness(parse("always[0, 5] (x > 0)"), s) == 1.0
    assert robustness(parse("eventually[1, 5] (x > 0)"), s) == -math.inf
    assert robustness(parse("x > 0 until y > -1"), s) == 1.0


def test_robustness_reads_time_as_t():
    s = trace([0.0, 0.0, 0.0], period=2.0)
    assert robustness_signal(parse("t >= 3"), s).tolist() == [-3.0, -1.0, 1.0]
    assert robustness(parse("eventually (time >= 3 and x > -1)"), s) == 1.0


def test_robustness_missing_signal_names_it():
    from app.stl import StlSignalError

    with pytest.raises(StlSignalError, match="'z'"):
        robustness(parse("z > 1"), trace([1.0]))
