"""The solver's own view of a formula: app.stl's tree with box predicates fused, ready for fast search.

Conjunctions of unit-coefficient inequalities over `x` and `y` (the authors' `x > 2 and x < 5 and
y > 3 and y < 6`, or `in(LivingRoom)`) become one `Box` atom whose robustness
min(x - x_lo, x_hi - x, y - y_lo, y_hi - y) equals the conjunction's, so the search can reason about
regions geometrically while its quantitative semantics stay identical to app.stl's. `implies` becomes
`or(not a, b)` (rtamt's max(-a, b)). Equal subtrees are shared, so one evaluation memo serves them all.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops

from app.stl import (
    Always,
    And,
    BoolConst,
    DistancePredicate,
    Eventually,
    Formula,
    Iff,
    Implies,
    InRegion,
    LinearPredicate,
    Next,
    Not,
    Or,
    Until,
    Xor,
)

INF = math.inf


@dataclass(frozen=True)
class Box:
    """An axis-aligned box (sides may be infinite); robustness is the min over its finite sides."""

    x_lo: float = -INF
    x_hi: float = INF
    y_lo: float = -INF
    y_hi: float = INF

    def intersect(self, other: Box) -> Box:
        return Box(
            max(self.x_lo, other.x_lo), min(self.x_hi, other.x_hi), max(self.y_lo, other.y_lo), min(self.y_hi, other.y_hi)
        )

    @property
    def empty(self) -> bool:
        return self.x_lo >= self.x_hi or self.y_lo >= self.y_hi

    @property
    def bounded(self) -> bool:
        return all(math.isfinite(v) for v in (self.x_lo, self.x_hi, self.y_lo, self.y_hi))

    def clip(self, bounds: Box, pad: float = 0.0) -> Box:
        return Box(
            max(self.x_lo, bounds.x_lo - pad),
            min(self.x_hi, bounds.x_hi + pad),
            max(self.y_lo, bounds.y_lo - pad),
            min(self.y_hi, bounds.y_hi + pad),
        )

    def depth(self, x: float, y: float) -> float:
        """Robustness of being inside at (x, y): positive inside, negative outside."""
        return min(x - self.x_lo, self.x_hi - x, y - self.y_lo, self.y_hi - y)

    def contains(self, x: float, y: float, tolerance: float = 0.0) -> bool:
        return self.depth(x, y) > -tolerance

    def inflate(self, margin: float) -> Box:
        return Box(self.x_lo - margin, self.x_hi + margin, self.y_lo - margin, self.y_hi + margin)

    @property
    def centre(self) -> tuple[float, float]:
        return ((self.x_lo + self.x_hi) / 2, (self.y_lo + self.y_hi) / 2)

    def area(self) -> float:
        return max(self.x_hi - self.x_lo, 0.0) * max(self.y_hi - self.y_lo, 0.0)


class Poly:
    """A polygonal region (`in(Name)` of a polygon region): robustness is the signed distance to its
    boundary, positive inside (app.scenarios' predicate), so every question the search asks of a `Box`
    (depth, containment, inflation, area) has the same meaning here.

    Equal when name and shape are equal; `inflate` and `clip` give new polygons (named after the region)."""

    __slots__ = ("name", "geometry", "_key", "_inflated", "_edges")

    def __init__(self, name: str, geometry: shapely.Polygon) -> None:
        self.name = name
        self.geometry = geometry
        shapely.prepare(geometry)
        self._key = (name, shapely.to_wkb(geometry))
        self._inflated: dict[float, Poly] = {}
        rings = [] if geometry.is_empty else [geometry.exterior, *geometry.interiors]
        starts, ends = [], []
        for ring in rings:
            coords = np.asarray(ring.coords, dtype=float)
            starts.append(coords[:-1])
            ends.append(coords[1:])
        self._edges = (np.concatenate(starts), np.concatenate(ends)) if rings else (np.zeros((0, 2)), np.zeros((0, 2)))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Poly) and other._key == self._key

    def __hash__(self) -> int:
        return hash(self._key)

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"Poly({self.name}, {len(self.vertices())} vertices)"

    bounded = True

    @property
    def empty(self) -> bool:
        return self.geometry.is_empty or self.geometry.area <= 0

    def depth_many(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance of each point (x, y) to the boundary, positive inside: the region predicate's
        value (`app.scenarios`' shapely distance), computed edge by edge in numpy, which for the few
        edges of a region is many times faster."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        shape = x.shape
        x, y = x.ravel(), y.ravel()
        out = np.empty(len(x))
        chunk = max(1, 2_000_000 // max(len(self._edges[0]), 1))
        for begin in range(0, len(x), chunk):
            out[begin : begin + chunk] = self._signed(x[begin : begin + chunk], y[begin : begin + chunk])
        return out.reshape(shape)

    def _signed(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        a, b = self._edges
        if len(a) == 0:
            return np.full(len(x), -math.inf)
        px, py = x[:, None], y[:, None]
        ax, ay, dx, dy = a[:, 0], a[:, 1], b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
        length2 = np.maximum(dx * dx + dy * dy, 1e-300)
        rx, ry = px - ax, py - ay
        t = np.clip((rx * dx + ry * dy) / length2, 0.0, 1.0)
        ex, ey = rx - t * dx, ry - t * dy
        distance = np.sqrt((ex * ex + ey * ey).min(axis=1))
        # even-odd crossings of a ray to +x (a point on the boundary has distance 0: its sign is moot)
        straddles = (ay > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            crossing_x = ax + (py - ay) * dx / np.where(dy == 0, 1.0, dy)
        inside = (straddles & (px < crossing_x)).sum(axis=1) % 2 == 1
        return np.where(inside, distance, -distance)

    def depth(self, x: float, y: float) -> float:
        return float(self._signed(np.array([float(x)]), np.array([float(y)]))[0])

    def contains(self, x: float, y: float, tolerance: float = 0.0) -> bool:
        return self.depth(x, y) > -tolerance

    def inflate(self, margin: float) -> Poly:
        """Grown (or, for a negative margin, shrunk) by `margin`: mitred corners, so the grown polygon
        keeps at least `margin` from the region everywhere, with no more vertices than it has."""
        margin = round(margin, 9)
        found = self._inflated.get(margin)
        if found is None:
            grown = self.geometry.buffer(margin, join_style="mitre", mitre_limit=3.0) if margin else self.geometry
            if isinstance(grown, shapely.MultiPolygon):  # a shrunk non-convex polygon may fall apart
                grown = max(grown.geoms, key=lambda g: g.area)
            found = Poly(self.name, grown if isinstance(grown, shapely.Polygon) else shapely.Polygon())
            self._inflated[margin] = found
        return found

    def clip(self, bounds: Box, pad: float = 0.0) -> Poly:
        area = shapely.box(bounds.x_lo - pad, bounds.y_lo - pad, bounds.x_hi + pad, bounds.y_hi + pad)
        if area.covers(self.geometry):
            return self
        clipped = self.geometry.intersection(area)
        return Poly(self.name, clipped if isinstance(clipped, shapely.Polygon) else shapely.Polygon())

    def vertices(self) -> list[tuple[float, float]]:
        """Corners of the outline and of any holes (a hole's corners are where paths inside it bend)."""
        if self.empty:
            return []
        rings = [self.geometry.exterior, *self.geometry.interiors]
        return [corner for ring in rings for corner in list(ring.coords)[:-1]]

    def outside(self, reach: float = 1000.0) -> Poly:
        """Everything within `reach` of the polygon but outside it (a hole in a square): what "always stay
        in here" forbids. The caller clips it to the map."""
        x_lo, y_lo, x_hi, y_hi = self.geometry.bounds
        square = shapely.box(x_lo - reach, y_lo - reach, x_hi + reach, y_hi + reach)
        return Poly(f"outside {self.name}", square.difference(self.geometry))

    @property
    def centre(self) -> tuple[float, float]:
        point = self.geometry.representative_point()
        return (point.x, point.y)

    def area(self) -> float:
        return float(self.geometry.area)

    def inradius(self) -> float:
        """Radius of the largest disc inside (the depth of its pole of inaccessibility)."""
        return 0.0 if self.empty else self.depth(*pole_of_inaccessibility(self.geometry))


def pole_of_inaccessibility(geometry: shapely.Polygon) -> tuple[float, float]:
    scale = max(geometry.bounds[2] - geometry.bounds[0], geometry.bounds[3] - geometry.bounds[1])
    point = shapely.ops.polylabel(geometry, tolerance=max(scale * 1e-3, 1e-6))
    return (point.x, point.y)


Shape = Box | Poly  # a region as the solver sees it


def shape_geometry(shape: Shape, bounds: Box, pad: float = 0.0) -> shapely.Polygon:
    """The shape as a shapely polygon (an unbounded box: its part inside the map grown by `pad`)."""
    if isinstance(shape, Poly):
        return shape.geometry
    b = shape.clip(bounds, pad)
    return shapely.box(b.x_lo, b.y_lo, b.x_hi, b.y_hi) if not b.empty else shapely.Polygon()


def shape_contains(outer: Shape, inner: Shape, bounds: Box) -> bool:
    """Whether `outer` covers `inner` (boxes compared exactly, side by side)."""
    if isinstance(outer, Box) and isinstance(inner, Box):
        return outer.x_lo <= inner.x_lo and outer.x_hi >= inner.x_hi and outer.y_lo <= inner.y_lo and outer.y_hi >= inner.y_hi
    return bool(shape_geometry(outer, bounds, 2.0).covers(shape_geometry(inner, bounds, 2.0)))


def is_region(node: Node) -> bool:
    """A region atom: a (fused) box or a polygon."""
    return node.op in ("box", "poly")


class Node:
    """One solver-IR node. `op` is one of the names below; `args` its children; `lo`/`hi` a window."""

    __slots__ = ("op", "args", "lo", "hi", "box", "name", "terms", "constant", "fn", "key")

    def __init__(self, op, args=(), lo=0.0, hi=INF, box=None, name=None, terms=(), constant=0.0, fn=None):
        self.op = op
        self.args = tuple(args)
        self.lo = lo
        self.hi = hi
        self.box = box
        self.name = name
        self.terms = terms
        self.constant = constant
        self.fn = fn
        self.key = (op, tuple(id(a) for a in self.args), lo, hi, box, name, terms, constant, id(fn) if fn else None)

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        if self.op == "box":
            return f"box[{self.name or ''}]{self.box}"
        window = f"[{self.lo},{self.hi}]" if self.op in ("ev", "alw", "until") else ""
        return f"{self.op}{window}({', '.join(map(repr, self.args))})"


class _Builder:
    def __init__(self, shapes: Mapping[str, shapely.Polygon]) -> None:
        self._interned: dict[tuple, Node] = {}
        self._shapes = shapes
        self._polys: dict[str, Poly] = {}

    def make(self, op, args=(), **kw) -> Node:
        node = Node(op, args, **kw)
        return self._interned.setdefault(node.key, node)

    def convert(self, formula: Formula) -> Node:
        match formula:
            case BoolConst(value=value):
                return self.make("const", constant=INF if value else -INF)
            case LinearPredicate():
                return self._linear(formula)
            case DistancePredicate(name=name, fn=fn):
                if name in self._shapes:
                    poly = self._polys.setdefault(name, Poly(name, self._shapes[name]))
                    return self.make("poly", box=poly, name=name, fn=fn)
                return self.make("dist", name=name, fn=fn)
            case InRegion(name=name, body=body):
                inner = self.convert(body)
                if inner.op == "box":
                    return self.make("box", box=inner.box, name=name)
                return inner
            case Not(child=child):
                return self.make("not", (self.convert(child),))
            case And(operands=operands):
                return self._junction("and", [self.convert(o) for o in operands])
            case Or(operands=operands):
                return self._junction("or", [self.convert(o) for o in operands])
            case Implies(left=left, right=right):
                return self._junction("or", [self.make("not", (self.convert(left),)), self.convert(right)])
            case Iff(left=left, right=right):
                return self.make("iff", (self.convert(left), self.convert(right)))
            case Xor(left=left, right=right):
                return self.make("xor", (self.convert(left), self.convert(right)))
            case Always(child=child, interval=interval):
                lo, hi = (0.0, INF) if interval is None else (interval.lo, interval.hi)
                return self.make("alw", (self.convert(child),), lo=lo, hi=hi)
            case Eventually(child=child, interval=interval):
                lo, hi = (0.0, INF) if interval is None else (interval.lo, interval.hi)
                return self.make("ev", (self.convert(child),), lo=lo, hi=hi)
            case Until(left=left, right=right, interval=interval):
                lo, hi = (0.0, INF) if interval is None else (interval.lo, interval.hi)
                return self.make("until", (self.convert(left), self.convert(right)), lo=lo, hi=hi)
            case Next(child=child):
                return self.make("next", (self.convert(child),))
        raise TypeError(f"the solver does not know the STL node {type(formula).__name__}")

    def _linear(self, predicate: LinearPredicate) -> Node:
        terms = tuple(predicate.terms)
        if len(terms) == 1 and terms[0][0] in ("x", "y") and abs(terms[0][1]) == 1.0:
            variable, coefficient = terms[0]
            greater = predicate.op in (">", ">=")
            bound = predicate.constant * coefficient  # c*v > k with c = +-1  <=>  v > k (c=1) or v < -k (c=-1)
            lower = greater == (coefficient > 0)
            if variable == "x":
                box = Box(x_lo=bound) if lower else Box(x_hi=bound)
            else:
                box = Box(y_lo=bound) if lower else Box(y_hi=bound)
            return self.make("box", box=box)
        sign = 1.0 if predicate.op in (">", ">=") else -1.0
        return self.make("lin", terms=tuple((v, sign * c) for v, c in terms), constant=sign * predicate.constant)

    def _junction(self, op: str, children: list[Node]) -> Node:
        flat: list[Node] = []
        for child in children:
            flat.extend(child.args if child.op == op else (child,))
        if op == "and":
            boxes = [c for c in flat if c.op == "box"]
            if len(boxes) > 1:
                merged = boxes[0].box
                for other in boxes[1:]:
                    merged = merged.intersect(other.box)
                names = list(dict.fromkeys(c.name for c in boxes if c.name))
                # a conjunction of named regions keeps every name ("LivingRoom&Kitchen") for explanations
                name = "&".join(names) if names and all(c.name for c in boxes) else None
                fused = self.make("box", box=merged, name=name)
                flat = [fused] + [c for c in flat if c.op != "box"]
        unique: list[Node] = []
        for child in flat:
            if all(child is not u for u in unique):
                unique.append(child)
        if len(unique) == 1:
            return unique[0]
        return self.make(op, unique)


def to_ir(formula: Formula, shapes: Mapping[str, shapely.Polygon] | None = None) -> Node:
    """The solver IR of an app.stl formula. `shapes`: the polygon regions' geometry by name (a distance
    predicate named after one becomes a `poly` atom the search can reason about geometrically)."""
    return _Builder(shapes or {}).convert(formula)


def walk(node: Node):
    """Every node once, parents before children."""
    seen: set[int] = set()
    stack = [node]
    while stack:
        current = stack.pop()
        if id(current) in seen:
            continue
        seen.add(id(current))
        yield current
        stack.extend(reversed(current.args))


def conjuncts(node: Node) -> list[Node]:
    return list(node.args) if node.op == "and" else [node]


def is_state(node: Node) -> bool:
    """A formula without temporal operators (its value at t depends on the sample at t only)."""
    return all(n.op not in ("ev", "alw", "until", "next") for n in walk(node))


def time_constants(node: Node) -> list[float]:
    """Absolute times the formula may care about: window ends, nested windows added up (capped)."""
    found: set[float] = set()

    def visit(n: Node, offset_lo: float, offset_hi: float) -> None:
        if n.op in ("ev", "alw", "until"):
            for base in {offset_lo, offset_hi}:
                found.add(base + n.lo)
                if math.isfinite(n.hi):
                    found.add(base + n.hi)
            hi = n.hi if math.isfinite(n.hi) else n.lo
            offset_lo, offset_hi = offset_lo + n.lo, offset_hi + hi
        for child in n.args:
            visit(child, offset_lo, offset_hi)

    visit(node, 0.0, 0.0)
    return sorted(c for c in found if 0.0 < c < 400.0)


def durations(node: Node) -> list[float]:
    """Lengths of `always` windows (dwell requirements)."""
    return sorted({n.hi - n.lo for n in walk(node) if n.op == "alw" and math.isfinite(n.hi) and n.hi > n.lo})
