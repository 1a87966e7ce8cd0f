"""Holding the final state: horizon, held_end, hold, hold_to_horizon, and robustness on held traces.

The robot stays at its final pose after a plan ends; a verdict must be the one for that robot, never
a vacuous one because the trace stopped early (issue 17)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.stl import (
    MAX_HOLD_SAMPLES,
    Always,
    Eventually,
    Next,
    Signal,
    StlSignalError,
    Until,
    held_end,
    hold,
    hold_to_horizon,
    horizon,
    parse,
    robustness,
    robustness_signal,
)
from app.stl._robustness import window_samples

from tests.utils.properties import examples
from .reference import held_value
from .strategies import formulas

KITCHEN = "(x > 0 and x < 1 and y > 0 and y < 2)"
START = (1.0, 3.0)  # the household start, outside the Kitchen


def standing_still(seconds: float, at=START, period: float = 0.1) -> Signal:
    return Signal.from_timed_waypoints([(0.0, *at), (seconds, *at)], period)


def into_the_kitchen() -> Signal:
    """From the start into the Kitchen at 1 m/s, arriving at 3.9 s and the trace ends there."""
    return Signal.from_timed_waypoints([(0.0, *START), (1.4, 1.0, 1.6), (3.9, 0.5, 1.0)], 0.1)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("x > 1", 0.0),
        ("eventually[10, 15] (x > 1)", 15.0),
        ("always[20, 25] (not (x > 1))", 25.0),
        ("always (eventually[0, 5] (x > 1))", 5.0),
        ("eventually[10,] (x > 1)", 10.0),
        ("always[2, 3] (eventually[1, 4] (x > 1) and next (y > 0))", 7.0),
        ("(x > 1) until[1, 2] (always[0, 3] (y > 0)) or eventually[0, 9] (y < 0)", 9.0),
        ("not always[1, 2] (x > 1) implies eventually[4, 5] (y > 0)", 5.0),
    ],
)
def test_horizon_is_the_sum_of_nested_upper_bounds(text, expected):
    assert horizon(parse(text)) == expected


def test_horizon_counts_next_as_the_given_step():
    formula = parse("next next eventually[0, 1] (x > 1)")
    assert horizon(formula) == 1.0
    assert horizon(formula, next_step=0.1) == pytest.approx(1.2)


def test_the_vacuous_always_beyond_the_end_is_judged_on_the_robot_standing_still():
    formula = parse(f"always[10, 15] {KITCHEN}")
    trace = standing_still(2.0)
    assert robustness(formula, trace) == math.inf  # the finite-trace rule (rtamt's): vacuous
    held = hold_to_horizon(formula, trace)
    assert held.held and held.t[-1] == pytest.approx(15.0)
    assert robustness(formula, held) == pytest.approx(-1.0)  # 1 m outside the Kitchen, for ever


def test_a_clause_past_the_end_is_checked_once_the_final_state_is_held():
    formula = parse(f"eventually[0, 5] {KITCHEN} and always[20, 25] (not {KITCHEN})")
    trace = into_the_kitchen()
    assert robustness(formula, trace) == pytest.approx(0.5)  # finite trace: the second clause is never checked
    held = hold_to_horizon(formula, trace)
    assert held.t[-1] == pytest.approx(25.0)
    assert robustness(formula, held) == pytest.approx(-0.5)  # it stays in the Kitchen past 20 s


@pytest.mark.parametrize(
    ("text", "end"),
    [
        (f"always (eventually[0, 5] {KITCHEN})", 3.9 + 5),
        (f"eventually[10, 15] {KITCHEN}", 15.0),
        (f"always[20, 25] (not {KITCHEN})", 25.0),
        (f"eventually[1, 2] {KITCHEN}", 3.9),  # the trace already covers the window
        (f"always[1, 2] (eventually (always[0, 5] {KITCHEN}))", 3.9 + 5),
        (f"next next {KITCHEN}", 3.9),
        (f"always (next {KITCHEN})", 3.9 + 0.1),
        (f"{KITCHEN} until (t >= 10)", 10.0),  # time goes on while the robot stands still
    ],
)
def test_held_end_covers_every_window_the_formula_opens(text, end):
    assert held_end(parse(text), into_the_kitchen()) == pytest.approx(end)


def test_held_end_is_within_end_plus_horizon():
    formula = parse(f"always (eventually[1, 5] {KITCHEN}) and eventually[2, 30] {KITCHEN}")
    trace = into_the_kitchen()
    assert held_end(formula, trace) == pytest.approx(30.0)
    assert held_end(formula, trace) <= trace.t[-1] + horizon(formula) + 1e-9


def test_unbounded_operators_over_a_window_are_finite_once_held():
    # finite traces end in an empty [1, 5] window: -inf (always) and +inf (eventually) whatever the trace
    trace = into_the_kitchen()
    for text, held_rho in [
        (f"always (eventually[1, 5] {KITCHEN})", 0.5),  # in the Kitchen from 3.9 s, 0.5 m inside
        (f"eventually (always[1, 5] {KITCHEN})", 0.5),
        ("always (eventually[1, 5] (x > 0.9))", -0.4),  # it ends at x = 0.5
        ("eventually (next (x > 5))", -4.0),  # x never exceeds 1
    ]:
        formula = parse(text)
        assert math.isinf(robustness(formula, trace)), text
        assert robustness(formula, hold_to_horizon(formula, trace)) == pytest.approx(held_rho), text


def test_hold_repeats_the_final_sample_at_the_sample_spacing():
    trace = Signal.from_timed_waypoints([(0.0, 0.0, 0.0), (1.0, 1.0, 0.0)], period=0.5, max_step=0.2)
    held = hold(trace, 2.0)
    assert held.held and not trace.held
    assert held.period == trace.period and held.base_period == 0.5
    assert np.allclose(np.diff(held.t), trace.period)
    assert held.t[-1] == pytest.approx(2.0)
    assert held.x[len(trace) :].tolist() == [1.0] * (len(held) - len(trace))
    assert len(hold(trace, 0.5)) == len(trace)  # before the end: nothing added, still held
    assert hold(trace, 0.5).held


def test_hold_refuses_an_endless_or_too_long_hold():
    trace = standing_still(1.0)
    with pytest.raises(StlSignalError, match="finite time"):
        hold(trace, math.inf)
    too_long = f"more than {MAX_HOLD_SAMPLES:,}: the formula looks too far ahead"
    with pytest.raises(StlSignalError, match=too_long):
        hold_to_horizon(parse("eventually[1e300, 1e301] (x > 1)"), trace)
    with pytest.raises(StlSignalError, match=too_long):
        hold_to_horizon(parse("eventually[99990, 100000] (x > 1)"), standing_still(1.0, period=0.02))


def test_held_robustness_signal_has_no_empty_window_at_the_end():
    trace = Signal.from_samples([0.0, 1.0, 2.0], [0.0, 3.0, 2.0], [0.0, 0.0, 0.0])
    formula = parse("eventually[1, 2] (x > 1)")
    assert robustness_signal(formula, trace).tolist() == [2.0, 1.0, -math.inf]
    assert robustness_signal(formula, hold(trace, 2.0)).tolist() == [2.0, 1.0, 1.0]


# -- the property: a held verdict does not depend on how long the robot is shown standing still ----

HELD_SIGNALS = st.builds(
    lambda xs, ys, period, densify: Signal.from_samples(
        np.arange(len(xs)) * period, xs, (ys + [0.0] * len(xs))[: len(xs)], max_step=densify
    ),
    st.lists(st.integers(0, 10).map(float), min_size=1, max_size=10),
    st.lists(st.integers(0, 10).map(float), min_size=1, max_size=10),
    st.sampled_from([0.5, 1.0]),
    st.sampled_from([None, None, 4.0]),  # 4 m: a few traces get a base stride above 1
)


# An unbounded operator on top reaches the end of the trace from every sample: where holding matters.
_SMALL = formulas(connectives=False, max_leaves=6)
HELD_FORMULAS = st.one_of(
    _SMALL,
    st.builds(Always, _SMALL),
    st.builds(Eventually, _SMALL),
    st.builds(lambda f, g: Until(f, g), _SMALL, _SMALL),
)


def _reach(formula, period: float) -> int:
    """Samples past the end beyond which nothing can change: more than every window and next, summed."""
    own = 0
    if isinstance(formula, (Always, Eventually, Until)) and formula.interval is not None:
        bound = formula.interval.hi if formula.interval.bounded else formula.interval.lo
        own = math.ceil(bound / period) + 1
    elif isinstance(formula, Next):
        own = 1
    return own + sum(_reach(child, period) for child in formula.children) + 1


def _windows_hold_samples(formula, period: float) -> bool:
    interval = getattr(formula, "interval", None)
    own = interval is None or window_samples(interval, period) is not None
    return own and all(_windows_hold_samples(child, period) for child in formula.children)


@examples(300)
@given(HELD_FORMULAS, HELD_SIGNALS, st.integers(0, 40))
def test_held_verdict_is_the_same_for_any_further_holding(formula, signal, extra_samples):
    held = hold_to_horizon(formula, signal)
    rho = robustness(formula, held)
    longer = robustness(formula, hold(signal, held.t[-1] + extra_samples * signal.period))
    assert longer == rho
    assert robustness(formula, hold(signal, signal.t[-1])) == rho  # marked held, not extended
    if _windows_hold_samples(formula, signal.period):
        assert math.isfinite(rho)


@examples(300)
@given(HELD_FORMULAS, HELD_SIGNALS)
def test_held_robustness_equals_the_robot_standing_still_for_ever(formula, signal):
    expected = held_value(formula, signal, reach=len(signal) * signal.base_stride + _reach(formula, signal.period) * signal.base_stride)
    assert robustness(formula, hold_to_horizon(formula, signal)) == expected
