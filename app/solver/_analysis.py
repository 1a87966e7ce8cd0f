"""What the search needs to know about a spec: visit targets, obstacles, gates, times, and proofs of
unsatisfiability.

- Hard obstacles: top-level `always (not A)` (also `always (not (A or B))`, `always (A and B)` as
  "stay inside" whose complement is forbidden).
- Gates: top-level `(not D) until K` or `((not D) until K) or always (not D)`: the boxes of D are
  obstacles until a visit to K (K may be `always[0,d] K'`: a dwell of d in K'). Chip doors and keys,
  the navigation charging rule and the household "not A until B" instructions are all gates.
- Targets: every bounded box of the formula that is not a hard obstacle (rooms, keys, goals, chargers),
  plus a free-space point, each with the point deepest inside it and farthest from other boxes.
- Visit sequences: the regions the formula's `eventually` / `until` / `always[a, b]` requirements
  name, in the order their nesting implies, each with its window (see `visit_sequences`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from app.solver._geometry import deep_point
from app.solver._ir import (
    Box,
    Node,
    Poly,
    Shape,
    conjuncts,
    durations,
    is_region,
    is_state,
    shape_contains,
    time_constants,
    walk,
)

INF = math.inf


@dataclass(frozen=True)
class Target:
    index: int
    name: str
    box: Shape
    point: tuple[float, float]
    clearance: float


@dataclass(frozen=True)
class Gate:
    """`boxes` are closed until a visit to one of `keys` that dwells at least `dwell` seconds."""

    boxes: tuple[Shape, ...]
    keys: tuple[Shape, ...]
    dwell: float


@dataclass(frozen=True)
class Step:
    """Be in `box` at some time in [lo, hi] after the arrival of step `anchor` (after t = 0 when None),
    and stay `dwell` seconds; `early`: the stay must already have begun at the window's start."""

    box: Shape
    lo: float
    hi: float
    anchor: int | None
    dwell: float = 0.0
    early: bool = False


MAX_SEQUENCES = 4  # alternatives kept when `or` branches multiply


@dataclass
class SpecInfo:
    root: Node
    bounds: Box
    start: tuple[float, float]
    hard: list[Shape]
    gates: list[Gate]
    soft: list[Shape]
    targets: list[Target]
    times: list[float]
    dwells: list[float]
    names: dict[Shape, str] = field(default_factory=dict)
    sequences: list[tuple[Step, ...]] = field(default_factory=list)


def _forbidden(node: Node) -> list[Shape] | None:
    """Regions where the state formula `node` is certainly false, if it has that simple shape."""
    if node.op == "not":
        inner = node.args[0]
        if is_region(inner):
            return [inner.box]
        if inner.op == "or" and all(is_region(a) for a in inner.args):
            return [a.box for a in inner.args]
        if inner.op == "or":
            parts = [_forbidden(Node("not", (a,))) for a in inner.args]
            known = [p for p in parts if p is not None]
            if len(known) == len(parts):
                return [b for p in known for b in p]
        return None
    if node.op == "and":
        parts = [_forbidden(a) for a in node.args]
        found = [b for p in parts if p for b in p]
        return found or None
    if node.op == "box":
        box = node.box
        out: list[Shape] = []
        if box.x_lo > -INF:
            out.append(Box(x_hi=box.x_lo))
        if box.x_hi < INF:
            out.append(Box(x_lo=box.x_hi))
        if box.y_lo > -INF:
            out.append(Box(y_hi=box.y_lo))
        if box.y_hi < INF:
            out.append(Box(y_lo=box.y_hi))
        return out
    if node.op == "poly":
        return [node.box.outside()]
    return None


def _boxes_of(node: Node) -> list[Shape] | None:
    if is_region(node):
        return [node.box]
    if node.op == "or" and all(is_region(a) for a in node.args):
        return [a.box for a in node.args]
    return None


def _gate(node: Node) -> Gate | None:
    until = None
    if node.op == "until" and node.lo == 0 and node.hi == INF:
        until = node
    elif node.op == "or" and len(node.args) == 2:
        for a, b in (node.args, node.args[::-1]):
            if a.op == "until" and a.lo == 0 and a.hi == INF and b.op == "alw" and b.lo == 0 and b.hi == INF:
                if b.args[0] is a.args[0]:
                    until = a
    if until is None:
        return None
    left, right = until.args
    if left.op != "not":
        return None
    gated = _boxes_of(left.args[0])
    dwell = 0.0
    if right.op == "alw" and right.lo == 0 and math.isfinite(right.hi):
        dwell = right.hi
        right = right.args[0]
    keys = _boxes_of(right)
    if not gated or not keys:
        return None
    return Gate(tuple(gated), tuple(keys), dwell)


def analyse(root: Node, bounds: Box, start: tuple[float, float], names: dict[Shape, str] | None = None) -> SpecInfo:
    names = dict(names or {})
    for n in walk(root):
        if is_region(n) and n.name and n.box not in names:
            names[n.box] = n.name
    hard: list[Shape] = []
    gates: list[Gate] = []
    for conjunct in conjuncts(root):
        if conjunct.op == "alw" and conjunct.lo == 0 and conjunct.hi == INF and is_state(conjunct.args[0]):
            forbidden = _forbidden(conjunct.args[0])
            if forbidden:
                hard.extend(forbidden)
                continue
        gate = _gate(conjunct)
        if gate is not None:
            gates.append(gate)
    hard = [b.clip(bounds, pad=2.0) for b in hard]
    hard = [b for b in hard if not b.empty]
    map_area = bounds.area()
    gated = {b for g in gates for b in g.boxes}
    region_like: list[Shape] = []
    for n in walk(root):
        if is_region(n):
            clipped = n.box.clip(bounds)
            # an inequality's half of the map is no place to visit; a named region of any size is
            large = clipped.area() >= 0.5 * map_area
            if not clipped.empty and n.box.bounded and (not large or n.name) and n.box not in region_like:
                region_like.append(n.box)
    # a region covering most of the map is no detour worth making around: legs may cross it
    soft = [b for b in region_like if b not in hard and b not in gated and b.clip(bounds).area() < 0.5 * map_area]
    targets: list[Target] = []
    avoid_for_points = hard + soft + list(gated)
    for box in region_like:
        if box in hard:
            continue
        others = [b for b in avoid_for_points if b != box and not shape_contains(b, box, bounds)]
        point, clearance = deep_point(box, bounds, [b for b in others if not shape_contains(box, b, bounds)])
        if clearance <= 0:
            point, clearance = deep_point(box, bounds, hard)
        if clearance > 0:
            targets.append(Target(len(targets), names.get(box, _box_text(box)), box, point, clearance))
    targets.append(Target(len(targets), "start", Box(start[0], start[0], start[1], start[1]), start, 0.0))
    return SpecInfo(
        root=root,
        bounds=bounds,
        start=start,
        hard=hard,
        gates=gates,
        soft=soft,
        targets=targets,
        times=time_constants(root),
        dwells=durations(root),
        names=names,
        sequences=visit_sequences(root),
    )


def visit_sequences(root: Node) -> list[tuple[Step, ...]]:
    """What the formula asks to visit, as steps in nesting order (one sequence per choice of `or` branches).

    `eventually[0, 30] (in(goal1) and eventually[0, 8] in(goal2))` gives goal1 within [0, 30], then
    goal2 within [0, 8] of that arrival; `always[5, 8] in(A)` gives A by 5, staying 3 s. Standing rules
    (`always` without a window end, gates) ask for no visit. The search starts from these sequences,
    each target reached with the keys its way needs and timed to its window: a chain a local search
    would have to assemble one insert at a time, while each insert alone scores worse."""
    gates = {id(c) for c in conjuncts(root) if _gate(c) is not None}
    alternatives: list[list[Step]] = [[]]
    for conjunct in conjuncts(root):
        if id(conjunct) not in gates:
            alternatives = _extend(alternatives, conjunct, None, 0.0, 0.0)
    return [tuple(steps) for steps in alternatives if steps]


def _extend(alternatives: list[list[Step]], node: Node, anchor: int | None, lo: float, hi: float) -> list[list[Step]]:
    """Each alternative extended by the steps that make `node` hold at some time in [lo, hi] after `anchor`."""
    if is_region(node):
        return [steps + [Step(node.box, lo, hi, anchor)] for steps in alternatives]
    if node.op == "ev" or node.op == "until":
        target = node.args[-1]
        return _extend(alternatives, target, anchor, lo + node.lo, hi + node.hi)
    if node.op == "alw":
        if not math.isfinite(node.hi):
            return alternatives
        body = node.args[0]
        if is_region(body):
            step = Step(body.box, lo + node.lo, hi + node.lo, anchor, node.hi - node.lo, early=True)
            return [steps + [step] for steps in alternatives]
        return _extend(alternatives, body, anchor, lo + node.lo, hi + node.lo)
    if node.op == "and":
        here = next((a for a in node.args if is_region(a)), None)
        if here is None:  # a dwell where the conjunction holds: `always[0, 3] in(A) and eventually[0, 9] in(B)`
            here = next((a for a in node.args if _is_dwell(a)), None)
        if here is None:
            for arg in node.args:
                alternatives = _extend(alternatives, arg, anchor, lo, hi)
            return alternatives
        extended = []
        for steps in _extend(alternatives, here, anchor, lo, hi):
            index = len(steps) - 1
            grown = [steps]
            for arg in node.args:
                if arg is not here:
                    grown = _extend(grown, arg, index, 0.0, 0.0)
            extended.extend(grown)
        return extended[:MAX_SEQUENCES]
    if node.op == "or":
        extended = []
        for arg in node.args:
            extended.extend(_extend(alternatives, arg, anchor, lo, hi))
        return extended[:MAX_SEQUENCES]
    return alternatives


def _is_dwell(node: Node) -> bool:
    return node.op == "alw" and node.lo == 0 and math.isfinite(node.hi) and is_region(node.args[0])


def _box_text(box: Shape) -> str:
    if isinstance(box, Poly):
        return box.name
    def f(v: float) -> str:
        return f"{v:g}"

    return f"box({f(box.x_lo)}, {f(box.x_hi)}, {f(box.y_lo)}, {f(box.y_hi)})"
