"""Agreement with rtamt (the authors' verifier) on the authors' dev rows, equal within 1e-9."""

import math

import numpy as np
import pytest
from hypothesis import given

from app.stl import Signal, StlSyntaxError, Until, parse, robustness, robustness_signal, to_text

from tests.utils.properties import examples
from .rtamt_oracle import RtamtSpec, assert_same
from .strategies import SIGNALS, formulas
from .trajectories import random_walk, room_tour, straight_line

pytestmark = pytest.mark.shared_data

TOURS = [
    ["Kitchen", "DiningRoom", "LivingRoom", "ExerciseRoom", "RestRoom"],
    ["LivingRoom", "MasterBedroom", "RestRoom2", "Bedroom", "Kitchen"],
]
# rtamt's bounded until costs window^2 per sample: beyond this many samples a window is too slow
# to check at that period (the row is still checked at the coarser periods).
MAX_RTAMT_UNTIL_WINDOW = 100
# rtamt pads a trace up to a window's far end: [20, 1000] at 0.1 s costs 10,000 samples per operator
MAX_RTAMT_BOUND_SAMPLES = 1000


def _trajectories(period: float) -> dict[str, Signal]:
    duration = 40.0 if period >= 0.5 else 12.0
    trajectories = {
        "walk": random_walk(period, duration, seed=int(period * 10)),
        "tour": room_tour(period, TOURS[int(period * 10) % 2]),
    }
    if period >= 0.5:  # at 0.1 s the line adds little but time
        trajectories["line"] = straight_line(period, duration)
    return trajectories


def _until_window(formula) -> float:
    own = formula.interval.hi if isinstance(formula, Until) and formula.interval else 0.0
    return max([own, *(_until_window(child) for child in formula.children)])


def _bounds(formula):
    interval = getattr(formula, "interval", None)
    own = [] if interval is None else [interval.lo, interval.hi]
    return own + [bound for child in formula.children for bound in _bounds(child)]


def _multiples_of(formula, period: float) -> bool:
    """rtamt refuses bounds that are not whole multiples of the period (a documented difference)."""
    return all(abs(b / period - round(b / period)) < 1e-9 for b in _bounds(formula) if math.isfinite(b))


def _rows_rtamt_parses(rows):
    for row in rows:
        for field in ("STL", "TASK_STL"):
            try:
                RtamtSpec(row[field], 1.0)
            except Exception:  # rtamt raises assorted types for what it cannot read
                continue
            yield row["id"], field, row[field]


@pytest.mark.slow
@pytest.mark.parametrize("period", [1.0, 0.5, 0.1])
def test_agreement_with_rtamt_on_dev_rows(household_dev_rows, period):
    trajectories = _trajectories(period)
    checked = 0
    for row_id, field, text in _rows_rtamt_parses(household_dev_rows):
        ours = parse(text)
        finite_bounds = [b for b in _bounds(ours) if math.isfinite(b)]
        if (
            _until_window(ours) / period > MAX_RTAMT_UNTIL_WINDOW
            or max(finite_bounds, default=0.0) / period > MAX_RTAMT_BOUND_SAMPLES
            or not _multiples_of(ours, period)
        ):
            continue
        reference = RtamtSpec(text, period)
        for name, signal in trajectories.items():
            assert_same(robustness_signal(ours, signal), reference.robustness_signal(signal), f"{row_id} {field} {name}")
        checked += 1
    assert checked >= (280 if period >= 0.5 else 270)


def test_rows_rtamt_cannot_parse_are_read_by_us(household_dev_rows):
    """`[30,]` and `inf` bounds, `t`/`time`: rtamt fails; we read them (cumltime stays an error)."""
    failing = []
    for row in household_dev_rows:
        for field in ("STL", "TASK_STL"):
            try:
                RtamtSpec(row[field], 0.1).robustness_signal(straight_line(0.1, 0.1))
            except Exception:  # rtamt raises assorted types for what it cannot read
                failing.append((row["id"], field))
    assert sorted(failing) == [
        ("household-048", "STL"),  # always[45,inf]
        ("household-113", "STL"),  # t >= 10
        ("household-113", "TASK_STL"),
        ("household-217", "STL"),  # cumltime(...)
        ("household-217", "TASK_STL"),
        ("household-287", "STL"),  # eventually[20, inf]
        ("household-362", "STL"),  # always[10,]
        ("household-446", "STL"),  # time >= 15
        ("household-446", "TASK_STL"),
        ("household-447", "STL"),  # always[15,]
    ]
    texts = {(row["id"], field): row[field] for row in household_dev_rows for field in ("STL", "TASK_STL")}
    for key in failing:
        if key[0] == "household-217":
            with pytest.raises(StlSyntaxError, match="cumltime"):
                parse(texts[key])
            continue
        assert math.isfinite(robustness(parse(texts[key]), room_tour(0.5, TOURS[0]))), key


def test_difference_open_bound_equals_rtamt_with_a_bound_past_the_end():
    signal = random_walk(0.5, 30.0, seed=3)
    box = "(x > 2 and x < 5 and y > 3 and y < 6)"
    for ours_text, rtamt_text in [
        (f"eventually[10,] {box}", f"eventually[10, 1000] {box}"),
        (f"always[10, inf] (not {box})", f"always[10, 1000] (not {box})"),
        (f"(not {box}) until[5,] {box}", f"(not {box}) until[5, 100] {box}"),
    ]:
        assert_same(robustness_signal(parse(ours_text), signal), RtamtSpec(rtamt_text, 0.5).robustness_signal(signal))


def test_difference_true_and_false_constants():
    signal = random_walk(1.0, 20.0, seed=4)
    with pytest.raises(Exception):
        RtamtSpec("true and eventually (x > 5)", 1.0)
    reference = RtamtSpec("eventually (x > 5)", 1.0).robustness_signal(signal)
    assert_same(robustness_signal(parse("true and eventually (x > 5)"), signal), reference)
    assert_same(robustness_signal(parse("false or eventually (x > 5)"), signal), reference)
    assert robustness(parse("always true"), signal) == math.inf


def test_difference_time_variable_reads_time_stamps():
    signal = random_walk(0.5, 20.0, seed=5)
    text = "eventually ((x > 2) and (t >= 10))"
    reference = RtamtSpec(text, 0.5, variables=("x", "t")).robustness_signal(signal, extra={"t": signal.t})
    assert_same(robustness_signal(parse(text), signal), reference)
    assert_same(robustness_signal(parse(text.replace("t >=", "time >=")), signal), reference)


def test_difference_bound_not_a_multiple_of_the_period():
    signal = random_walk(0.1, 5.0, seed=6)
    with pytest.raises(Exception, match="multiple|[Ss]ampling"):
        RtamtSpec("eventually[0, 0.25] (x > 1)", 0.1).robustness_signal(signal)
    # ours: the samples whose time from now lies in [0, 0.25] s, i.e. [0, 0.2]; [0.05, 0.25] is [0.1, 0.2]
    assert_same(
        robustness_signal(parse("eventually[0, 0.25] (x > 1)"), signal),
        RtamtSpec("eventually[0, 0.2] (x > 1)", 0.1).robustness_signal(signal),
    )
    assert_same(
        robustness_signal(parse("always[0.05, 0.25] (x > 1)"), signal),
        RtamtSpec("always[0.1, 0.2] (x > 1)", 0.1).robustness_signal(signal),
    )
    # a window holding no sample is empty: vacuous always, impossible eventually
    assert robustness(parse("always[0.02, 0.08] (x > 100)"), signal) == math.inf
    assert robustness(parse("eventually[0.02, 0.08] (x > -100)"), signal) == -math.inf


def test_difference_one_sample_trace_is_defined():
    signal = Signal.from_samples([0.0], [3.0], [1.0])
    assert robustness(parse("always (x > 1) and eventually[0, 5] (y < 2)"), signal) == 1.0
    assert robustness(parse("next (x > 100)"), signal) == math.inf


def test_difference_uneven_time_stamps_are_resampled_not_ignored():
    # rtamt counts samples and ignores the stamps; we refuse uneven stamps unless given a period
    from app.stl import StlSignalError

    t = np.array([0.0, 1.0, 1.5, 3.0])
    x = np.array([0.0, 2.0, 3.0, 6.0])
    with pytest.raises(StlSignalError, match="uneven"):
        Signal.from_samples(t, x, x)
    resampled = Signal.from_samples(t, x, x, period=0.5)
    assert resampled.t.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert resampled.x.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    with pytest.raises(StlSignalError, match="strictly increase"):
        Signal.from_samples([0.0, 1.0, 1.0], [0, 1, 2], [0, 1, 2])


@examples(300)
@given(formulas(connectives=False), SIGNALS.filter(lambda s: len(s) >= 2))
def test_random_formulas_agree_with_rtamt(formula, signal):
    # rtamt needs bounds that are multiples of the period and two samples at least; an open end
    # becomes the trace's length (rtamt's until costs window^2 per sample)
    text = to_text(formula).replace("inf]", f"{len(signal) * signal.period:g}]")
    bounds_ok = all(
        abs(b / signal.period - round(b / signal.period)) < 1e-9 for b in _bounds(formula) if np.isfinite(b)
    )
    if not bounds_ok:
        return
    assert_same(robustness_signal(formula, signal), RtamtSpec(text, signal.period).robustness_signal(signal), text)


@pytest.mark.parametrize(
    "text",
    ["next (x > 3)", "next next (x > 3 and y < 4)", "not next (x > 3) or next next (y > 2)", "(x > 3) iff next (y < 4)"],
)
def test_next_on_a_densified_trace_agrees_with_rtamt_at_the_base_period(text):
    base = random_walk(0.1, 4.0, seed=8)
    dense = Signal.from_samples(base.t, base.x, base.y, max_step=0.05)
    assert dense.base_period == pytest.approx(0.1) and dense.base_stride > 1
    reference = RtamtSpec(text, 0.1).robustness_signal(base)
    assert_same(robustness_signal(parse(text), base), reference, text)
    assert_same(robustness_signal(parse(text), dense)[:: dense.base_stride], reference, text)


@pytest.mark.parametrize(
    "text",
    ["x == 3", "eventually (2*x == y + 6)", "always[0, 2] (x == 3 or y > 4)", "not (x == 3) until (y == 2)"],
)
def test_equality_agrees_with_rtamt(text):
    # integer positions so that equality is met at some samples
    signal = Signal.from_samples(np.arange(12) * 0.5, [1, 3, 3, 4, 2, 3, 5, 6, 3, 3, 1, 0], [2, 0, 2, 4, 2, 1, 2, 0, 4, 2, 2, 2])
    assert_same(robustness_signal(parse(text), signal), RtamtSpec(text, 0.5).robustness_signal(signal), text)


def test_difference_single_equals_is_a_comparison_not_rtamts_assignment():
    signal = Signal.from_samples(np.arange(4) * 1.0, [1, 3, 4, 2.5], [0, 0, 0, 0])
    assert RtamtSpec("x = 3", 1.0).robustness_signal(signal).tolist() == [3.0] * 4  # rtamt: the value 3
    assert_same(robustness_signal(parse("x = 3"), signal), RtamtSpec("x == 3", 1.0).robustness_signal(signal))
