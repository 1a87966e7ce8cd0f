"""Property tests: the vectorised engine against the literal definitions, negation flips the sign,
round trips through text, the window and until kernels against naive loops."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from app.stl import Not, parse, robustness, robustness_signal, to_text

from tests.utils.properties import examples
from .reference import value
from .strategies import SIGNALS, formulas

@examples(500)
@given(formulas(), SIGNALS)
def test_vectorised_equals_literal_definitions(formula, signal):
    expected = [value(formula, signal, i) for i in range(len(signal))]
    assert robustness_signal(formula, signal).tolist() == expected


@examples(300)
@given(formulas(), SIGNALS)
def test_negation_flips_the_sign(formula, signal):
    assert robustness(Not(formula), signal) == -robustness(formula, signal)


@examples(300)
@given(formulas())
def test_to_text_round_trips(formula):
    assert parse(to_text(formula)) == formula


def _naive_window(values, lo, hi, reduce, empty):
    n = len(values)
    out = []
    for i in range(n):
        stop = n if hi is None else min(n, i + hi + 1)
        part = values[i + lo : stop] if i + lo < n else []
        out.append(reduce(part) if len(part) else empty)
    return out


def _naive_until(left, right, lo, hi):
    n = len(left)
    out = []
    for i in range(n):
        stop = n if hi is None else min(n, i + hi + 1)
        best = -np.inf
        for j in range(i + lo, stop):
            best = max(best, min(right[j], min(left[i:j], default=np.inf)))
        out.append(best)
    return out


window_cases = st.tuples(
    st.integers(1, 700),
    st.integers(0, 300),
    st.one_of(st.none(), st.integers(0, 400)),
    st.integers(0, 2**32 - 1),
)


@examples(150)
@given(window_cases)
def test_sliding_windows_both_methods_equal_naive(case):
    from app.stl._windows import sliding

    n, lo, width, seed = case
    hi = None if width is None else lo + width
    values = np.random.default_rng(seed).normal(size=n).round(2)
    assert sliding(values, lo, hi, np.minimum).tolist() == _naive_window(values, lo, hi, min, np.inf)
    assert sliding(values, lo, hi, np.maximum).tolist() == _naive_window(values, lo, hi, max, -np.inf)


@examples(50)
@given(window_cases.map(lambda c: (min(c[0], 160), c[1] % 40, None if c[2] is None else c[2] % 150, c[3])))
def test_until_scan_equals_naive(case):
    from app.stl._windows import until_bounded, until_unbounded

    n, lo, width, seed = case
    rng = np.random.default_rng(seed)
    left, right = rng.normal(size=n).round(1), rng.normal(size=n).round(1)
    hi = None if width is None else lo + width
    assert until_bounded(left, right, lo, hi).tolist() == _naive_until(left, right, lo, hi)
    assert until_unbounded(left, right).tolist() == _naive_until(left, right, 0, None)
