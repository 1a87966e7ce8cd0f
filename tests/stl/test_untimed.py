"""`untimed` (the authors' bound dropping) and `relax_untimed` (the sound relaxation, docs/stl.md)."""

from hypothesis import given

from app.stl import (
    BoolConst,
    Signal,
    parse,
    relax_untimed,
    robustness,
    robustness_signal,
    to_nnf,
    untimed,
)

from tests.utils.properties import examples
from .strategies import formulas, timed_paths

REGIONS = {
    "C": parse("x > 0 and x < 2 and y > 0 and y < 2"),
    "G": parse("x > 6 and x < 8 and y > 6 and y < 8"),
    "K": parse("x > 3 and x < 4 and y > 0 and y < 10"),
}


def relaxed(text: str):
    return relax_untimed(parse(text, REGIONS))


def test_relax_bounded_always_from_now_becomes_a_point_requirement():
    assert relaxed("always[0, 3] in(C)") == parse("in(C)", REGIONS)
    assert relaxed("always[0,] in(C)") == parse("always in(C)", REGIONS)
    assert relaxed("always in(C)") == parse("always in(C)", REGIONS)


def test_relax_later_window_of_always_may_lie_past_the_end_so_nothing_survives():
    assert relaxed("always[5, 8] in(C)") == BoolConst(True)
    assert relaxed("eventually in(G) and always[45,] in(G)") == parse("eventually in(G)", REGIONS)


def test_relax_bounded_eventually_and_until_lose_their_bounds():
    assert relaxed("eventually[2, 9] in(G)") == parse("eventually in(G)", REGIONS)
    assert relaxed("not in(K) until[0, 5] in(G)") == parse("not in(K) until in(G)", REGIONS)
    assert relaxed("eventually(always[0, 3] in(G))") == parse("eventually in(G)", REGIONS)


def test_relax_works_on_negation_normal_form():
    # not eventually[0,5] G  ==  always[0,5] not G  ->  not G now
    assert relaxed("not eventually[0, 5] in(G)") == parse("not in(G)", REGIONS)
    # the antecedent of implies is negative: always[0,3] there is an eventually[0,3] not
    assert relaxed("always[0, 3] in(C) implies eventually[0, 9] in(G)") == parse(
        "eventually not in(C) or eventually in(G)", REGIONS
    )
    assert relaxed("in(C) iff eventually[0, 2] in(G)") == parse(
        "in(C) and eventually in(G) or not in(C) and not in(G)", REGIONS
    )
    # rtamt's xor is |a - b| >= 0: it holds on every trace, and so does its relaxation
    assert relaxed("in(C) xor in(G)") == BoolConst(True)
    assert relaxed("not (in(C) iff in(G))") == BoolConst(True)
    assert relaxed("not (in(C) xor in(G))") == parse("in(C) and in(G) or not in(C) and not in(G)", REGIONS)


def test_relax_negated_until_kept_only_without_timing_inside():
    assert relaxed("not (in(C) until in(G))") == parse("not (in(C) until in(G))", REGIONS)
    assert relaxed("not (in(C) until[0, 4] in(G))") == BoolConst(True)
    assert relaxed("not (eventually[0, 2] in(C) until in(G))") == BoolConst(True)


def test_relax_next_keeps_nothing_but_its_negation_keeps_an_eventually():
    assert relaxed("next in(G)") == BoolConst(True)
    assert relaxed("not next in(G)") == parse("eventually not in(G)", REGIONS)


def test_relax_accepts_a_correct_path_that_untimed_rejects():
    """Issue 4's case: stay 3 s in C, then reach G within 20 s. Timed: satisfied; the authors' untimed
    variant demands `always in(C)` and rejects the path; the relaxation accepts it."""
    spec = parse("always[0, 3] in(C) and eventually[0, 20] in(G)", REGIONS)
    path = [(1.0, 1.0), (7.0, 7.0)]
    timed = Signal.from_timed_waypoints([(0.0, 1.0, 1.0), (3.5, 1.0, 1.0), (10.0, 7.0, 7.0)], period=0.5)
    assert robustness(spec, timed) > 0
    dense = Signal.from_path(path)
    assert robustness(untimed(spec), dense) < 0
    assert robustness(relax_untimed(spec), dense) > 0


def test_relax_still_rejects_a_path_no_timing_can_save():
    spec = parse("not in(K) until[0, 30] in(G)", REGIONS)  # reach G without crossing the strip K
    through_k = Signal.from_path([(1.0, 1.0), (7.0, 7.0)])
    assert robustness(relax_untimed(spec), through_k) < 0
    around = Signal.from_path([(1.0, 1.0), (1.0, 9.5), (7.0, 9.5), (7.0, 7.0)])
    assert robustness(relax_untimed(spec), around) < 0  # K spans y 0..10: every route crosses it


@examples(300)
@given(formulas(connectives=False))
def test_nnf_keeps_robustness_exactly(formula):
    signal = Signal.from_timed_waypoints([(0.0, 1.0, 2.0), (4.0, 9.0, 7.0), (7.0, 3.0, 5.0)], period=0.5)
    assert robustness_signal(to_nnf(formula), signal).tolist() == robustness_signal(formula, signal).tolist()


@examples(400)
@given(formulas(), timed_paths)
def test_relax_is_sound_timing_that_satisfies_implies_relaxed_path_holds(formula, rows):
    """If a timing of the path satisfies the formula (with a margin above the sampling step), the
    relaxation holds on the densified index-time path."""
    timed = Signal.from_timed_waypoints(rows, period=0.5, max_step=0.05)
    if robustness(formula, timed) <= 0.1:
        return
    path = Signal.from_path([(x, y) for _, x, y in rows], max_step=0.05)
    assert robustness(relax_untimed(formula), path) >= 0


def test_untimed_drops_every_bound():
    assert untimed(parse("always[0, 3] (x > 1 until[2, 5] eventually[1,] y < 2)")) == parse(
        "always (x > 1 until eventually y < 2)"
    )
