"""The search's objective: app.stl robustness, split over the spec's top-level boolean structure.

Plain robustness is a min over the conjuncts, so it only sees the worst one: fixing any other
requirement changes nothing until the worst is fixed too. The search climbs the *shortfall* instead:
the sum over top-level conjuncts of how far each is below a margin (the best branch of a disjunction
or implication), 0 when every one meets it. A requirement to be inside a thin region (a 0.2 m door)
asks for at most 80 % of half its width.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import shapely

from app.solver._ir import Node, Poly, to_ir
from app.stl import And, DistancePredicate, Formula, Implies, Not, Or, Signal, map_children, robustness

_UNMET = -1e3  # an empty `eventually` window (-inf) counts as this far below the margin


class Objective:
    """`shortfall(signal, margin)` and `rho(signal)` of one spec (parts compiled once)."""

    def __init__(self, spec: Formula, shapes: Mapping[str, shapely.Polygon] | None = None) -> None:
        """`shapes`: the polygon regions' geometry by name (their depth caps the margin, as a box's does;
        their predicates are evaluated by `fast_regions`)."""
        self._shapes = shapes or {}
        self.spec = fast_regions(spec, self._shapes)
        self._tree = self._split(self.spec, depth=0)

    def _split(self, formula: Formula, depth: int):
        if depth < 4:
            if isinstance(formula, And):
                return ("and", [self._split(f, depth + 1) for f in formula.operands])
            if isinstance(formula, Or):
                return ("or", [self._split(f, depth + 1) for f in formula.operands])
            if isinstance(formula, Implies):
                return ("or", [self._split(Not(formula.left), depth + 1), self._split(formula.right, depth + 1)])
        return ("leaf", (formula, _margin_cap(to_ir(formula, self._shapes))))

    def shortfall(self, signal: Signal, margin: float) -> float:
        return self._shortfall(self._tree, signal, margin)

    def _shortfall(self, node, signal: Signal, margin: float) -> float:
        kind, body = node
        if kind == "and":
            return sum(self._shortfall(child, signal, margin) for child in body)
        if kind == "or":
            return max(self._shortfall(child, signal, margin) for child in body)
        formula, cap = body
        value = float(robustness(formula, signal))
        if value == -math.inf or math.isnan(value):
            return _UNMET
        return min(value - min(margin, cap), 0.0)

    def rho(self, signal: Signal) -> float:
        return float(robustness(self.spec, signal))


def _margin_cap(node: Node) -> float:
    """The most margin a requirement can have: 80 % of the deepest point of the thinnest region it must be
    inside (half a box's shorter side, a polygon's inradius)."""
    halves: list[float] = []

    def visit(n: Node, positive: bool) -> None:
        if n.op == "box" and positive and n.box.bounded:
            halves.append(min(n.box.x_hi - n.box.x_lo, n.box.y_hi - n.box.y_lo) / 2)
        elif n.op == "poly" and positive and isinstance(n.box, Poly):
            halves.append(n.box.inradius())
        for child in n.args:
            visit(child, (not positive) if n.op == "not" else positive)

    visit(node, True)
    return 0.8 * min(halves) if halves else math.inf


class _RegionDepth:
    """A polygon predicate for the search: the same signed distance in numpy (`Poly.depth_many`), kept for
    the last signal it saw, since every conjunct the objective scores asks for it again."""

    def __init__(self, poly: Poly) -> None:
        self.poly = poly
        self._seen: tuple[object, np.ndarray] | None = None

    def __call__(self, values: Mapping[str, np.ndarray]) -> np.ndarray:
        if self._seen is not None and self._seen[0] is values:
            return self._seen[1]
        result = self.poly.depth_many(values["x"], values["y"])
        self._seen = (values, result)  # a strong reference: the same dict is the same signal
        return result


def fast_regions(formula: Formula, shapes: Mapping[str, shapely.Polygon]) -> Formula:
    """`formula` with each polygon region's predicate evaluated by `_RegionDepth` (same values)."""
    if not shapes:
        return formula
    depths = {name: _RegionDepth(Poly(name, geometry)) for name, geometry in shapes.items()}
    done: dict[int, Formula] = {}

    def rewrite(node: Formula) -> Formula:
        found = done.get(id(node))
        if found is not None:
            return found
        if isinstance(node, DistancePredicate):
            result: Formula = dataclasses.replace(node, fn=depths[node.name]) if node.name in depths else node
        else:
            result = map_children(node, rewrite)
        done[id(node)] = result
        return result

    return rewrite(formula)
