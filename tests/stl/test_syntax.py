"""The AST helpers tree walkers share: `children` and `map_children`."""

from hypothesis import given

from app.stl import (
    Always,
    And,
    BoolConst,
    InRegion,
    Interval,
    LinearPredicate,
    Next,
    Not,
    Until,
    map_children,
    parse,
)

from tests.utils.properties import examples
from .strategies import formulas

A = LinearPredicate((("a", 1.0),), ">", 0.0)
B = LinearPredicate((("b", 1.0),), ">", 0.0)


def _negate_leaves(node):
    return Not(node) if isinstance(node, LinearPredicate) else map_children(node, _negate_leaves)


def test_map_children_rebuilds_every_kind_of_operand_and_keeps_the_rest():
    formula = Until(Always(A, Interval(1.0, 2.0)), And((A, Next(B))), Interval(0.0, 5.0))
    assert _negate_leaves(formula) == Until(
        Always(Not(A), Interval(1.0, 2.0)), And((Not(A), Next(Not(B)))), Interval(0.0, 5.0)
    )


def test_map_children_returns_a_leaf_as_it_is():
    for leaf in (A, BoolConst(True)):
        assert map_children(leaf, lambda child: BoolConst(False)) is leaf


def test_map_children_of_a_region_maps_its_body_and_keeps_the_name():
    region = InRegion("Kitchen", parse("x > 0 and x < 1"))
    mapped = map_children(region, lambda body: BoolConst(True))
    assert mapped == InRegion("Kitchen", BoolConst(True))


@examples(200)
@given(formulas())
def test_map_children_with_identity_gives_an_equal_formula_whose_operands_are_the_children(formula):
    seen = []
    assert map_children(formula, lambda child: seen.append(child) or child) == formula
    assert tuple(seen) == formula.children
