"""Parser: the authors' dialect, precedence, errors with a column and a caret, fuzzing."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

import app.stl as stl
from app.stl import (
    Always,
    And,
    BoolConst,
    Eventually,
    Iff,
    Implies,
    InRegion,
    Interval,
    LinearPredicate,
    Next,
    Not,
    Or,
    StlSyntaxError,
    Until,
    Xor,
    parse,
    to_text,
    untimed,
)
from tests.utils.properties import examples

A = LinearPredicate((("a", 1.0),), ">", 0.0)
B = LinearPredicate((("b", 1.0),), ">", 0.0)
C = LinearPredicate((("c", 1.0),), ">", 0.0)
KITCHEN = parse("x > 0 and x < 1 and y > 0 and y < 2")
REGIONS = {"Kitchen": KITCHEN, "LivingRoom": parse("x > 2 and x < 5 and y > 3 and y < 6")}


def test_public_names_are_exactly_all():
    public = {name for name in dir(stl) if not name.startswith("_")}
    assert public == set(stl.__all__)


def test_parse_precedence_matches_rtamt():
    # loosest first: xor < iff < implies < or < and < until < unary
    assert parse("a > 0 xor b > 0 iff c > 0") == Xor(A, Iff(B, C))
    assert parse("a > 0 iff b > 0 implies c > 0") == Iff(A, Implies(B, C))
    assert parse("a > 0 implies b > 0 or c > 0") == Implies(A, Or((B, C)))
    assert parse("a > 0 or b > 0 and c > 0") == Or((A, And((B, C))))
    assert parse("a > 0 and b > 0 until c > 0") == And((A, Until(B, C)))
    assert parse("not a > 0 until c > 0") == Until(Not(A), C)
    assert parse("always a > 0 until c > 0") == Until(Always(A), C)


def test_parse_binary_operators_are_left_associative():
    assert parse("a > 0 implies b > 0 implies c > 0") == Implies(Implies(A, B), C)
    assert parse("a > 0 until b > 0 until c > 0") == Until(Until(A, B), C)
    assert parse("a > 0 iff b > 0 iff c > 0") == Iff(Iff(A, B), C)
    assert parse("a > 0 and b > 0 and c > 0") == And((A, B, C))
    assert parse("(a > 0 and b > 0) and c > 0") == And((And((A, B)), C))


def test_parse_bounds_in_every_spelling():
    assert parse("always[0, 3](a > 0)") == Always(A, Interval(0.0, 3.0))
    assert parse("always[0:3](a > 0)") == Always(A, Interval(0.0, 3.0))
    assert parse("eventually[30,](a > 0)") == Eventually(A, Interval(30.0, math.inf))
    assert parse("eventually[45, inf](a > 0)") == Eventually(A, Interval(45.0, math.inf))
    assert parse("eventually[0, 1.5] (a > 0)") == Eventually(A, Interval(0.0, 1.5))
    assert parse("a > 0 until[0, 10] b > 0") == Until(A, B, Interval(0.0, 10.0))
    assert parse("next(a > 0)") == Next(A)
    assert parse("true and false") == And((BoolConst(True), BoolConst(False)))


def test_parse_affine_comparisons_normalise():
    assert parse("x + 0.5*y > 2") == LinearPredicate((("x", 1.0), ("y", 0.5)), ">", 2.0)
    assert parse("2 < x") == LinearPredicate((("x", 1.0),), ">", 2.0)
    assert parse("(x - 1) * 2 <= -y") == LinearPredicate((("x", 2.0), ("y", 1.0)), "<=", 2.0)
    assert parse("x > -1.5e1") == LinearPredicate((("x", 1.0),), ">", -15.0)


def test_parse_region_resolves_to_named_body():
    assert parse("always not in(Kitchen)", REGIONS) == Always(Not(InRegion("Kitchen", KITCHEN)))


def test_parse_unknown_region_suggests_close_name():
    with pytest.raises(StlSyntaxError) as caught:
        parse("eventually in(Kichen)", REGIONS)
    error = caught.value
    assert error.column == 15
    assert "unknown region 'Kichen'. Did you mean 'Kitchen'?" in error.message
    assert str(error).splitlines()[-1] == "  " + " " * 14 + "^"


def test_parse_region_without_table_is_an_error():
    with pytest.raises(StlSyntaxError, match="no region table"):
        parse("in(Kitchen)")


@pytest.mark.parametrize(
    ("text", "column", "message"),
    [
        ("x >", 4, "expected a signal or a number but found end of formula"),
        ("(x > 1", 7, "expected ')' but found end of formula"),
        ("x > 1)", 6, "unexpected ')' after a complete formula (unbalanced parentheses?)"),
        ("always[5, 2](x > 1)", 7, "time bound [5, 2] has its upper end below its lower end"),
        ("always[-1, 2](x > 1)", 8, "time bounds must not be negative"),
        ("eventualy(x > 1)", 1, "unknown operator 'eventualy'. Did you mean 'eventually'?"),
        ("x != 3", 3, "'!=' is not supported: its robustness |a - b| is never negative, so it would hold on every "
                      "trace; compare with < <= > >= or =="),
        ("x => 3", 4, "expected a signal or a number but found '>'"),
        ("eventually[infinity, 5](x > 1)", 12, "expected a number of seconds in a time bound but found 'infinity'"),
        ("eventualy[0,5] x > 1", 1, "unknown operator 'eventualy'. Did you mean 'eventually'?"),
        ("alwyas not x > 1", 1, "unknown operator 'alwyas'. Did you mean 'always'?"),
        ("x * y > 1", 3, "product of two signals: only affine expressions are supported"),
        ("x > 1 & y > 2", 7, "unexpected character '&'"),
        ("", 1, "the formula is empty"),
        ("always", 7, "expected a formula but found end of formula"),
    ],
)
def test_parse_errors_name_problem_and_column(text, column, message):
    with pytest.raises(StlSyntaxError) as caught:
        parse(text)
    assert (caught.value.message, caught.value.column) == (message, column)
    lines = str(caught.value).splitlines()
    assert lines[1] == "  " + text
    assert lines[2] == "  " + " " * (column - 1) + "^"


@pytest.mark.parametrize("text", ["x = 3", "x == 3", "3 == x", "-x == -3", "(x == 3)"])
def test_parse_equality_is_both_non_strict_comparisons(text):
    x = (("x", 1.0),)
    assert parse(text) == And((LinearPredicate(x, "<=", 3.0), LinearPredicate(x, ">=", 3.0)))


def test_parse_equality_of_affine_expressions_round_trips():
    formula = parse("eventually (2*x == y + 6) and always (x = 1 or y == 2)")
    assert parse(to_text(formula)) == formula


@pytest.mark.parametrize("word", ["inf", "infinity"])
def test_parse_inf_and_infinity_as_an_open_upper_bound(word):
    assert parse(f"always[10, {word}](a > 0)") == Always(A, Interval(10.0, math.inf))
    assert parse(f"a > 0 until[0:{word}] b > 0") == Until(A, B, Interval(0.0, math.inf))
    with pytest.raises(StlSyntaxError, match=f"found keyword '{word}'"):
        parse(f"{word} > 3")


def test_parse_authors_cumulative_time_is_rejected_clearly():
    with pytest.raises(StlSyntaxError, match="unknown operator 'cumltime'"):
        parse("always((cumltime(x>2 and x<5) >= 12) implies eventually(x > 4))")


def test_parse_deep_nesting_is_a_syntax_error_not_a_crash():
    with pytest.raises(StlSyntaxError, match="nested more than"):
        parse("(" * 500 + "x > 1" + ")" * 500)
    with pytest.raises(StlSyntaxError, match="nested more than"):
        parse("not " * 500 + "x > 1")


def test_parse_flat_conjunction_of_64_parenthesised_regions_is_not_counted_as_nesting():
    """Issue 25 item 7: each closed `(in(...))` used to leave its backtracked level counted."""
    for term in ("(in(Kitchen))", "eventually[0,5](in(Kitchen))", "always(not (in(LivingRoom)))"):
        formula = " and ".join([term] * 64)
        assert len(parse(formula, REGIONS).children) == 64, term


def test_parse_nesting_limit_counts_open_levels_and_names_the_column():
    assert parse("(" * 64 + "in(Kitchen)" + ")" * 64, REGIONS) == InRegion("Kitchen", KITCHEN)
    too_deep = "(" * 65 + "in(Kitchen)" + ")" * 65
    with pytest.raises(StlSyntaxError, match="nested more than 64 levels deep") as raised:
        parse(too_deep, REGIONS)
    assert raised.value.column == 65


@pytest.mark.shared_data
def test_parse_every_dev_row_round_trips_and_untimed_equals_task_stl(household_dev_rows):
    parsed = 0
    for row in household_dev_rows:
        try:
            timed = parse(row["STL"])
        except StlSyntaxError as error:
            assert "cumltime" in error.message, (row["id"], str(error))
            continue
        task = parse(row["TASK_STL"])
        assert parse(to_text(timed)) == timed, row["id"]
        assert untimed(timed) == task, row["id"]
        parsed += 1
    assert parsed == len(household_dev_rows) - 1  # household-217 uses cumltime(...)


_TOKENS = st.sampled_from(
    ["x", "y", "1", "2.5", "-", "+", "*", "/", "0", ">", "<", ">=", "<=", "=", "(", ")", "[", "]", ",", ":", "inf",
     "and", "or", "not", "implies", "iff", "xor", "always", "eventually", "until", "next", "true", "false", "in",
     "Kitchen", "(Kitchen)", "cumltime", " ", "\t", "#", "1e999", "é"]
)


@examples(400)
@given(st.lists(_TOKENS, max_size=30).map(" ".join))
def test_fuzz_token_soup_raises_only_syntax_errors(text):
    try:
        formula = parse(text, REGIONS)
    except StlSyntaxError:
        return
    assert parse(to_text(formula), REGIONS) == formula


@examples(300)
@given(st.text(max_size=60))
def test_fuzz_arbitrary_text_raises_only_syntax_errors(text):
    try:
        parse(text, REGIONS)
    except StlSyntaxError as error:
        assert 1 <= error.column <= len(text) + 1


def test_engine_imports_nothing_else_of_ours():
    import subprocess
    import sys

    code = "import sys, app.stl; print(sorted(m for m in sys.modules if m.startswith(('app.', 'workers'))))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    modules = eval(result.stdout)  # our own subprocess's printed list
    assert [m for m in modules if not m.startswith("app.stl")] == []
