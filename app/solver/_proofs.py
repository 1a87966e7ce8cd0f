"""Sound proofs that a spec cannot be satisfied from a start position (the solver's "unsatisfiable").

Necessary conditions, each derived syntactically from the formula and checked geometrically:
1. At t = 0: `now(f)` is a state formula the first sample must satisfy (a state conjunct, `always[0,b]`,
   `until`, `eventually[0,0]`, through and/or). If the start violates it, nothing can help.
2. Some time later: `sometime(f)` lists state formulas that must hold at some sample (an `eventually`'s
   body, an `until`'s goal, and the goal of `always (A implies eventually B)` once A is required). Each
   must hold somewhere in the part of the plane connected to the start once the `always (not ...)`
   obstacles are removed (the checked trajectory is continuous: it is densified before the check).
3. Endless responses: with top-level rules `always (A implies eventually B)`, look at the last moment
   at which any rule's region (reachable from a required one) holds, or at the final position if the
   robot ends in one (it is held there forever, so the rules keep firing there): every rule triggered
   there must be met at that same place. If no region can hold together with all it leads to, no
   plan satisfies the spec (two rooms that each demand a later visit to the other).
4. Traps: `always (A implies (always[0,d] A and ...))` with A required keeps the robot in A to the end,
   and the held final state stays there forever, so each `eventually` the rule demands must be met at
   that final position, inside A.
5. Contradictions of the untimed relaxation: a required region that lies wholly inside a region the
   spec must always avoid (`eventually in(A) and always not in(A)`): rho <= 0 on every trace.
6. Deadlines: `deadline_requirements` lists state formulas that must hold at some sample in an
   absolute window [lo, hi] (eventually / until windows added up through nesting, an `always`'s first
   moment, conjunctions). One needed by `hi` whose every point lies farther from the start than
   v_max * hi, measured around the always-avoided regions (doors count as open, which only shortens
   the way), cannot be met by a robot that never exceeds v_max.
7. The final position: the robot is held at its last pose for ever, so an open-ended `always[a,] f`
   judges f on that standing robot too, where every window sees the same point: `always eventually
   in(A)` (any window on the eventually) needs the plan to end in A. `final_requirements` collects
   what must hold at the final position (through `and`, nested windows, `eventually always`); if no
   point reachable from the start meets them all (a patrol between two disjoint rooms), no plan can.
Every verdict judges the robot held at its final state (docs/stl.md, "Holding the final state"), so
none of these reads a window that opens after the plan ends as met vacuously or as empty.
The geometry is checked on a 5 cm grid, so "cut off" means: no trajectory with a robustness margin
above a few centimetres exists (a path along the zero-width seam between two touching obstacles has
rho = 0 exactly and no controller can follow it). A spec that passes every check may still be
unsatisfiable; the search then gives up at its budget.

Not a proof: a spec whose requirements lie past `MAX_PLAN_S` (no earlier than an hour) may well be
satisfiable (drive to the Kitchen and stay there, for `eventually[3700, 3705] in(Kitchen)`), but its
windows lie past the longest plan the solver makes: `beyond_plans_reason` says so, and the solver
gives up at once instead of searching.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from app.solver._analysis import SpecInfo
import shapely

from app.solver._geometry import SOLID_SHRINK, polygons_hit, segments_hit, shortest_paths
from app.solver._ir import Box, Node, Poly, Shape, conjuncts, is_state, shape_contains, shape_geometry, walk

INF = math.inf
CELL = 0.05
MAX_GRID_CELLS = 4_000_000  # the proof grid's size limit (a 100 m x 100 m map); larger maps get no proof
MAX_PLAN_S = 3600.0  # the longest plan (robot time) the solver makes: 36 000 samples at dt = 0.1


def state_value(node: Node, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Robustness of a state formula at points (x, y)."""
    op = node.op
    if op == "box":
        b = node.box
        out = np.full(x.shape, INF)
        for value in (x - b.x_lo, b.x_hi - x, y - b.y_lo, b.y_hi - y):
            out = np.minimum(out, value)
        return out
    if op == "lin":
        out = np.full(x.shape, -node.constant)
        for name, coefficient in node.terms:
            if name == "x":
                out = out + coefficient * x
            elif name == "y":
                out = out + coefficient * y
            else:
                return np.full(x.shape, INF)  # depends on time or another signal: no spatial constraint
        return out
    if op == "const":
        return np.full(x.shape, node.constant)
    if op == "not":
        return -state_value(node.args[0], x, y)
    if op == "and":
        return np.minimum.reduce([state_value(a, x, y) for a in node.args])
    if op == "or":
        return np.maximum.reduce([state_value(a, x, y) for a in node.args])
    if op == "poly":
        return polygon_depth(node.box, x, y)
    if op == "dist":
        return np.asarray(node.fn({"x": x, "y": y}), dtype=float)
    return np.full(x.shape, INF)  # iff / xor: no claim


EXACT_BAND = 4 * CELL  # a polygon's depth is computed exactly within this of its bounding box
EXACT_POINTS = 64  # so few points are always computed exactly (the start, a single position)


def polygon_depth(poly: Poly, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A polygon's signed distance at the points: exact within `EXACT_BAND` of its bounding box, and
    -`EXACT_BAND` farther out, where the exact value is lower still. The proofs compare these values
    only with thresholds between -CELL and 0, where both agree (also under `not`, `and`, `or`), so a
    grid of the whole map costs what the cells near the polygon do."""
    if x.size <= EXACT_POINTS:
        return poly.depth_many(x, y)
    x_lo, y_lo, x_hi, y_hi = poly.geometry.bounds
    near = (x >= x_lo - EXACT_BAND) & (x <= x_hi + EXACT_BAND) & (y >= y_lo - EXACT_BAND) & (y <= y_hi + EXACT_BAND)
    out = np.full(x.shape, -EXACT_BAND)
    if near.any():
        out[near] = poly.depth_many(x[near], y[near])
    return out


def now(node: Node) -> Node | None:
    """A state formula the first sample must satisfy for `node` to hold at t = 0 (None: no claim)."""
    if is_state(node):
        return node if not _reads_time(node) else None
    op = node.op
    if op == "and":
        parts = [p for p in (now(a) for a in node.args) if p is not None]
        return Node("and", parts) if parts else None
    if op == "or":
        options = [now(a) for a in node.args]
        claims = [p for p in options if p is not None]
        return None if len(claims) < len(options) else Node("or", claims)
    if op == "alw" and node.lo == 0:
        return now(node.args[0])
    if op == "ev" and node.hi == 0:
        return now(node.args[0])
    if op == "until" and node.lo == 0:
        left, right = now(node.args[0]), now(node.args[1])
        return None if left is None or right is None else Node("or", [left, right])
    return None


def sometime(node: Node) -> list[Node]:
    """State formulas that must each hold at some sample for `node` to hold at t = 0."""
    op = node.op
    if op == "and":
        found = [s for a in node.args for s in sometime(a)]
        return found + [c for c in _triggered(node, found)]
    if op == "ev":
        inner = now(node.args[0])
        return ([inner] if inner is not None else []) + sometime_inside(node.args[0])
    if op == "until":
        inner = now(node.args[1])
        return [inner] if inner is not None else []
    if op == "alw" and node.lo == 0:
        return sometime(node.args[0]) if not is_state(node.args[0]) else [node.args[0]]
    current = now(node)
    return [current] if current is not None else []


def sometime_inside(node: Node) -> list[Node]:
    """Requirements of an `eventually`'s body beyond its first sample (nested eventuallys)."""
    if node.op == "and":
        return [s for a in node.args if not is_state(a) for s in sometime(a)]
    if not is_state(node):
        return sometime(node)
    return []


def response_rules(node: Node) -> list[tuple[Node, Node]]:
    """Top-level `always (A implies eventually[a,b] B)` with A a state formula: (A, the `eventually`)."""
    rules = []
    for conjunct in conjuncts(node):
        if conjunct.op == "alw" and conjunct.lo == 0 and conjunct.hi == INF and conjunct.args[0].op == "or":
            body = conjunct.args[0]
            negated = [a.args[0] for a in body.args if a.op == "not" and is_state(a.args[0])]
            consequences = [a for a in body.args if a.op == "ev"]
            if len(negated) == 1 and len(consequences) == len(body.args) - 1 == 1:
                rules.append((negated[0], consequences[0]))
    return rules


def _triggered(node: Node, required: list[Node]) -> list[Node]:
    """`always (A implies eventually B)` with A required: B is required too (repeated to a fixpoint)."""
    rules = response_rules(node)
    added: list[Node] = []
    known = {signature(r) for r in required}
    fired: set[int] = set()
    changed = True
    while changed:
        changed = False
        for number, (trigger, consequence) in enumerate(rules):
            if number not in fired and signature(trigger) in known:
                fired.add(number)
                changed = True
                for found in sometime(consequence):
                    if signature(found) not in known:
                        known.add(signature(found))
                        added.append(found)
    return added


def signature(node: Node) -> tuple:
    """Structural identity (nodes built by `now` are new objects with the same meaning)."""
    return (node.op, node.box, node.lo, node.hi, node.terms, node.constant, tuple(signature(a) for a in node.args))


def _reads_time(node: Node) -> bool:
    return any(n.op == "lin" and any(name not in ("x", "y") for name, _ in n.terms) for n in walk(node))


def describe(node: Node, names: dict[Shape, str]) -> str:
    op = node.op
    if op == "poly":
        return f"in {node.name}"
    if op == "box":
        name = names.get(node.box) or node.name
        if name:
            return " and ".join(f"in {part}" for part in name.split("&"))
        return f"in {_box(node.box)}"
    if op == "not":
        return f"not ({describe(node.args[0], names)})"
    if op in ("and", "or"):
        return f" {op} ".join(f"({describe(a, names)})" if a.op in ("and", "or") else describe(a, names) for a in node.args)
    if op == "lin":
        return " + ".join(f"{c:g}*{v}" for v, c in node.terms) + f" > {node.constant:g}"
    if op == "const":
        return "true" if node.constant > 0 else "false"
    return op


def _box(box: Box) -> str:
    parts = []
    if box.x_lo > -INF:
        parts.append(f"x > {box.x_lo:g}")
    if box.x_hi < INF:
        parts.append(f"x < {box.x_hi:g}")
    if box.y_lo > -INF:
        parts.append(f"y > {box.y_lo:g}")
    if box.y_hi < INF:
        parts.append(f"y < {box.y_hi:g}")
    return "(" + " and ".join(parts) + ")" if parts else "everywhere"


def deadline_requirements(node: Node, lo: float = 0.0, hi: float = 0.0) -> list[tuple[Node, float, float]]:
    """(state formula, lo, hi): for `node` to hold at some time in [lo, hi], each state formula must hold
    at some sample in its absolute window [lo, hi]. On the held trace every window has its samples, so
    `always[a, b] f` at t needs f at t + a (its first moment), whatever the plan's length."""
    if is_state(node):
        state = now(node)
        return [(state, lo, hi)] if state is not None else []
    op = node.op
    if op == "and":
        return [r for a in node.args for r in deadline_requirements(a, lo, hi)]
    if op == "ev":
        return deadline_requirements(node.args[0], lo + node.lo, hi + node.hi)
    if op == "alw":
        return deadline_requirements(node.args[0], lo + node.lo, hi + node.lo)
    if op == "until":
        return deadline_requirements(node.args[1], lo + node.lo, hi + node.hi)
    return []


def unsatisfiable_reason(info: SpecInfo, v_max: float = INF) -> str | None:
    """Why the spec cannot hold from `info.start` for a robot no faster than `v_max`, or None when no
    necessary condition fails."""
    root = info.root
    sx, sy = info.start
    initial = now(root)
    if initial is not None:
        value = float(state_value(initial, np.array([sx]), np.array([sy]))[0])
        if value < 0:
            failing = [c for c in conjuncts(initial) if float(state_value(c, np.array([sx]), np.array([sy]))[0]) < 0]
            what = describe(failing[0] if failing else initial, info.names)
            return f"at t = 0 the spec needs the robot to be {what}, but it starts at ({sx:g}, {sy:g})"
    windows = deadline_requirements(root)
    requirements = sometime(root)
    for requirement in requirements:
        covering = _covered_by_obstacle(requirement, info)
        if covering is not None:
            return (
                f"the spec needs the robot to be {describe(requirement, info.names)} at some time, but also never "
                f"to be {describe(Node('box', box=covering), info.names)}, which covers all of it"
            )
    if _Grid.cells(info) > MAX_GRID_CELLS:
        return None  # a map too large for the proof grid: no claim (the search still runs)
    grid = _Grid(info)
    if math.isfinite(v_max):
        found = _too_far(windows, grid, info, v_max)
        if found is not None:
            return found
    for check in (_endless, _trapped, _cannot_end):
        found = check(root, requirements, grid, info.names)
        if found is not None:
            return found
    for requirement in requirements:
        if not grid.reachable(requirement):
            what = describe(requirement, info.names)
            if not grid.anywhere(requirement):
                return f"the spec needs the robot to be {what} at some time, and no point of the map is"
            return (
                f"the spec needs the robot to be {what} at some time, but every such point is cut off from the "
                f"start ({sx:g}, {sy:g}) by regions it must always avoid"
            )
    return None


def beyond_plans_reason(info: SpecInfo) -> str | None:
    """Why the solver does not search for this spec, though it may be satisfiable: a requirement no
    earlier than `MAX_PLAN_S` lies past the longest plan the solver makes. None when none does."""
    for requirement, lo, _ in deadline_requirements(info.root):
        if lo > MAX_PLAN_S:
            return (
                f"the spec's windows lie past the longest plan the solver makes ({MAX_PLAN_S:g} s): it needs the "
                f"robot to be {describe(requirement, info.names)} no earlier than t = {lo:g} s"
            )
    return None


def _led_to(starts: list[tuple], successors: dict[tuple, list[Node]]) -> dict[tuple, Node]:
    """Every consequence the rules lead to from the `starts` (signatures), by signature, starts excluded."""
    found: dict[tuple, Node] = {}
    seen = set(starts)
    pending = list(starts)
    while pending:
        for consequence in successors.get(pending.pop(), []):
            key = signature(consequence)
            if key not in seen:
                seen.add(key)
                found[key] = consequence
                pending.append(key)
    return found


def _endless(root: Node, required: list[Node], grid: _Grid, names: dict[Shape, str]) -> str | None:
    """Responses that can never stop: with rules "after A, eventually B", take the last moment at which
    any region reachable from a required one through the rules holds (the held final state, if the
    robot ends in one); every rule from it must be met at that same place, so the region and everything
    it leads to must hold at one point. If that is impossible for every such region, no plan can
    satisfy the spec."""
    responses = [(trigger, now(consequence.args[0])) for trigger, consequence in response_rules(root)]
    rules = [(signature(a), a, b) for a, b in responses if b is not None and not _reads_time(a)]
    if not rules:
        return None
    by_signature = {key: node for key, node, _ in rules}
    successors: dict[tuple, list[Node]] = {}
    for key, _, consequence in rules:
        successors.setdefault(key, []).append(consequence)
    closure = [signature(r) for r in required if signature(r) in by_signature]
    if not closure:
        return None
    led_to = _led_to(closure, successors)
    if any(key not in by_signature for key in led_to):
        return None  # a region with no rule of its own can hold at the end
    seen = set(closure) | set(led_to)
    for key in seen:
        together = [by_signature[key], *_led_to([key], successors).values()]
        if grid.anywhere(Node("and", together)):
            return None
    chain = ", ".join(f"{describe(a, names)} -> eventually {describe(b, names)}" for _, a, b in rules if signature(a) in seen)
    return (
        f"the spec's responses never end ({chain}): after the last such visit another is still owed, and no "
        "point satisfies them all at once, so no plan can satisfy it"
    )


def _trapped(root: Node, required: list[Node], grid: _Grid, names: dict[Shape, str]) -> str | None:
    """A region that keeps the robot: `always (A implies (always[0,d] A and ...))` with d > 0 means
    every sample in A needs A for d more seconds, so once in A the robot ends in A and, held there,
    stays in A forever. Every `eventually` the rule also demands is then due at that final position."""
    wanted = {signature(r) for r in required}
    for conjunct in conjuncts(root):
        if not (conjunct.op == "alw" and conjunct.lo == 0 and conjunct.hi == INF and conjunct.args[0].op == "or"):
            continue
        body = conjunct.args[0].args
        negated = [a.args[0] for a in body if a.op == "not" and is_state(a.args[0])]
        if len(negated) != 1 or len(body) != 2:
            continue
        region = negated[0]
        response = next(a for a in body if not (a.op == "not" and a.args[0] is region))
        parts = conjuncts(response)
        keeps = any(
            p.op == "alw" and p.lo == 0 and p.hi > 0 and signature(p.args[0]) == signature(region) for p in parts
        )
        if not keeps or signature(region) not in wanted:
            continue
        for part in parts:
            if part.op == "ev":
                goal = now(part.args[0])
                if goal is not None and not grid.anywhere(Node("and", [region, goal])):
                    return (
                        f"once {describe(region, names)} the robot can never leave (each moment there needs "
                        f"{_window_text(next(p for p in parts if p.op == 'alw'))} more), so it ends there and stays, "
                        f"where it would also have to be {describe(goal, names)}"
                    )
    return None


def final_requirements(node: Node) -> list[tuple[Node, str, Node]]:
    """(state formula, prefix, part): what must hold at the plan's final position for `node` to hold at
    some time, and the part of `node` that demands it (read as prefix + part in messages). An open-ended
    `always[a,] f` covers the held tail, where f's value is `at_rest(f)`'s at the final position; an
    `eventually`, `until` or bounded `always` that holds holds its operand at some time, whose own
    final requirements follow."""
    op = node.op
    if op == "and":
        return [r for a in node.args for r in final_requirements(a)]
    if op == "alw" and node.hi == INF:
        parts = conjuncts(node.args[0])
        found = [(at_rest(p), "always ", p) for p in parts]
        return [(rest, prefix, part) for rest, prefix, part in found if rest is not None]
    if op in ("alw", "ev"):
        return final_requirements(node.args[0])
    if op == "until":
        return final_requirements(node.args[1])
    return []


def at_rest(node: Node) -> Node | None:
    """A state formula that holds at a point whenever `node` holds on a robot standing there for ever
    (None: no claim). Exact for state formulas, `eventually`, `next`, `and` and `or`: on a constant
    trace every window sees the same value. An `eventually` over a window holding no sample (-inf) and
    an `until` (min(f, g) or g) are at most their goal, so the goal is a sound weakening; an `always`
    over such a window is +inf, so a bounded one is read only when it surely holds a sample."""
    if is_state(node):
        return node if not _reads_time(node) else None
    op = node.op
    if op == "and":
        parts = [p for p in (at_rest(a) for a in node.args) if p is not None]
        return Node("and", parts) if parts else None
    if op == "or":
        alternatives = [at_rest(a) for a in node.args]
        kept = [p for p in alternatives if p is not None]
        return Node("or", kept) if len(kept) == len(alternatives) else None
    if op in ("ev", "next"):
        return at_rest(node.args[0])
    if op == "alw" and (node.lo == 0 or node.hi - node.lo >= 1.0):  # robots sample at dt <= 1 s
        return at_rest(node.args[0])
    if op == "until":
        return at_rest(node.args[1])
    return None


def _cannot_end(root: Node, required: list[Node], grid: _Grid, names: dict[Shape, str]) -> str | None:
    """The plan's final position must meet every final requirement at once (proof 7)."""
    found = [(r, _quote(prefix, part, names)) for r, prefix, part in final_requirements(root)]
    if not found or grid.reachable(Node("and", [r for r, _ in found])):
        return None
    held = "the plan ends with the robot held at its last pose for ever, so"
    unmet = next(((r, source) for r, source in found if not grid.reachable(r)), None)
    if unmet is not None:
        requirement, source = unmet
        return f"{held} {source} needs it to end {describe(requirement, names)}, and no point it can reach is"
    for i, (first, first_source) in enumerate(found):
        for second, second_source in found[i + 1 :]:
            if not grid.reachable(Node("and", [first, second])):
                return (
                    f"{held} {first_source} needs it to end {describe(first, names)} and {second_source} needs it "
                    f"to end {describe(second, names)}; no point it can reach is both, so it cannot end in both. "
                    "For a patrol, write the visits as a sequence of eventuallies with windows (docs/formulas.md)"
                )
    listed = "; ".join(f"{source} needs it to end {describe(r, names)}" for r, source in found)
    return f"{held} {listed}; no point it can reach meets them all at once"


def _quote(prefix: str, node: Node, names: dict[Shape, str]) -> str:
    """A short reading of a part for messages: 'always eventually in Kitchen'."""
    words = [prefix.strip()] if prefix else []
    while node.op in ("alw", "ev") and len(node.args) == 1:
        words.append("always" if node.op == "alw" else "eventually")
        node = node.args[0]
    words.append(describe(node, names) if is_state(node) else "(...)")
    return "'" + " ".join(words) + "'"


def _covered_by_obstacle(requirement: Node, info: SpecInfo) -> Shape | None:
    """A hard obstacle that contains every point where the region-shaped `requirement` holds."""
    region_ops = ("box", "poly")
    boxes = [requirement.box] if requirement.op in region_ops else None
    if requirement.op == "or" and all(a.op in region_ops for a in requirement.args):
        boxes = [a.box for a in requirement.args]
    if requirement.op == "and":
        boxes = [a.box for a in requirement.args if a.op in region_ops][:1] or None
    if not boxes:
        return None
    covering = None
    for box in boxes:
        region = box.clip(info.bounds, pad=2.0)
        if region.empty:
            continue
        inside = next((h for h in info.hard if shape_contains(h, region, info.bounds)), None)
        if inside is None:
            return None
        covering = covering or inside
    return covering


def _too_far(windows: list[tuple[Node, float, float]], grid: _Grid, info: SpecInfo, v_max: float) -> str | None:
    """A requirement needed by time `hi` whose every point is farther than v_max * hi from the start."""
    due: dict[tuple, tuple[Node, float]] = {}
    for requirement, _, hi in windows:  # hi = 0: the start itself, checked by `now`
        if 0 < hi < INF and _box_built(requirement):  # other predicates: their cells are no safe stand-ins
            key = signature(requirement)
            if key not in due or hi < due[key][1]:
                due[key] = (requirement, hi)
    distance: _DistanceBound | None = None
    for requirement, hi in sorted(due.values(), key=lambda item: item[1]):
        xs, ys = grid.cells_of(requirement)
        if not xs.size:
            continue
        reach = v_max * hi + CELL  # a region point is within a cell of a centre
        nearest = float(np.min(np.hypot(xs - info.start[0], ys - info.start[1])))
        if nearest <= reach:
            distance = distance or _DistanceBound(info)
            nearest = distance.lower_bound(xs, ys)
            if nearest <= reach:
                continue
        nearest = max(0.0, nearest - CELL)
        return (
            f"the spec needs the robot to be {describe(requirement, info.names)} by t = {hi:g} s, but every such "
            f"point is at least {nearest:.2f} m from the start ({info.start[0]:g}, {info.start[1]:g}) around the "
            f"regions it must always avoid: {nearest / v_max:.2f} s at the robot's top speed of {v_max:g} m/s"
        )
    return None


def _box_built(node: Node) -> bool:
    """Built of regions (boxes, polygons: 1-Lipschitz depths, so a cell centre stands for its cell)."""
    return all(n.op in ("box", "poly", "and", "or", "not", "const") for n in walk(node))


class _DistanceBound:
    """Lower bounds on the length of a path from the start that avoids the always-avoided regions.

    The regions are shrunk by a millimetre each (a seam between two stays open); a shortest path among
    them bends only at their corners and where their edges cross (the corners of their union; with
    polygons, shapely's union gives them), so Dijkstra over those points, with an edge wherever the
    straight segment misses every region's interior, gives exact geodesic distances d(c) to them.
    A path to a point p leaves its last bend c (or the start) along a free segment, so its length is at
    least d(c) + |c - p| over the bends c that see p (`lower_bound`)."""

    SHRINK = 1e-3
    CHUNK = 256  # cells whose visibility is tested at once
    VISIBILITY_WORK = 2_000_000  # segment tests one bound may make before settling for a weaker one

    def __init__(self, info: SpecInfo) -> None:
        boxes = [b.inflate(-self.SHRINK) for b in info.hard if isinstance(b, Box)]
        boxes = [b for b in boxes if not b.empty]
        points = [(x, y) for b in boxes for x in (b.x_lo, b.x_hi) for y in (b.y_lo, b.y_hi)]
        for i, a in enumerate(boxes):
            for b in boxes[i + 1 :]:
                for x in (a.x_lo, a.x_hi):
                    for y in (b.y_lo, b.y_hi):
                        if a.y_lo <= y <= a.y_hi and b.x_lo <= x <= b.x_hi:
                            points.append((x, y))
                for x in (b.x_lo, b.x_hi):
                    for y in (a.y_lo, a.y_hi):
                        if b.y_lo <= y <= b.y_hi and a.x_lo <= x <= a.x_hi:
                            points.append((x, y))
        polygons = [p.inflate(-self.SHRINK) for p in info.hard if isinstance(p, Poly)]
        polygons = [p for p in polygons if not p.empty]
        solid = None
        if polygons:
            union = shapely.union_all([p.geometry for p in polygons] + [shape_geometry(b, info.bounds, 2.0) for b in boxes])
            for part in getattr(union, "geoms", [union]):
                for ring in [part.exterior, *part.interiors]:
                    points.extend(tuple(c) for c in list(ring.coords)[:-1])
            solid = _solid(polygons, SOLID_SHRINK)
        nodes = np.array([info.start] + points, dtype=float)
        n = len(nodes)
        lengths = np.full((n, n), np.inf)
        if n > 1:
            ii, jj = np.triu_indices(n, 1)
            free = ~segments_hit(nodes[ii], nodes[jj], _box_array(boxes)).any(axis=1)
            free &= ~polygons_hit(nodes[ii], nodes[jj], solid)
            ii, jj = ii[free], jj[free]
            lengths[ii, jj] = lengths[jj, ii] = np.linalg.norm(nodes[ii] - nodes[jj], axis=1)
        distance = shortest_paths(lengths)[0]
        reached = np.isfinite(distance)
        self.nodes, self.node_distance = nodes[reached], distance[reached]  # the start first, at 0
        # Seen from a bend, a cell centre within a cell of a point the bend sees is seen past the
        # regions shrunk by a cell (the two segments share the bend and end that close), so these
        # decide which bends see a cell.
        self._sight_boxes = _box_array([b for b in (b.inflate(-CELL) for b in boxes) if not b.empty])
        self._sight_solid = _solid([p for p in (p.inflate(-CELL) for p in polygons) if not p.empty], 0.0)

    def lower_bound(self, xs: np.ndarray, ys: np.ndarray) -> float:
        """A lower bound on the path length from the start to the nearest of the cell centres (xs, ys)
        of a requirement, less than a cell's half-diagonal over the true distance to its region.

        Cells are taken in the order of the bound with visibility ignored (min over bends of
        d(c) + |c - q|), each then bounded over the bends that see it, until the next cell's
        visibility-free bound is no lower than the best found (or the work limit is reached: the
        visibility-free bound of what is left stands in for it)."""
        cells = np.stack([xs, ys], axis=1)
        blind = np.full(len(cells), np.inf)
        for begin in range(0, len(cells), 4096):
            part = cells[begin : begin + 4096]
            spans = np.linalg.norm(part[None, :, :] - self.nodes[:, None, :], axis=2)
            blind[begin : begin + 4096] = (self.node_distance[:, None] + spans).min(axis=0)
        order = np.argsort(blind)
        best, work = np.inf, 0
        for begin in range(0, len(order), self.CHUNK):
            chunk = order[begin : begin + self.CHUNK]
            if blind[chunk[0]] >= best:
                break
            work += len(chunk) * len(self.nodes)
            if work > self.VISIBILITY_WORK:
                return float(min(best, blind[chunk[0]]))
            p = np.repeat(self.nodes, len(chunk), axis=0)
            q = np.tile(cells[chunk], (len(self.nodes), 1))
            hidden = segments_hit(p, q, self._sight_boxes).any(axis=1) | polygons_hit(p, q, self._sight_solid)
            lengths = np.repeat(self.node_distance, len(chunk)) + np.linalg.norm(q - p, axis=1)
            best = min(best, float(np.where(hidden, np.inf, lengths).min()))
        return float(best)


def _box_array(boxes: list[Box]) -> np.ndarray:
    return np.array([[b.x_lo, b.x_hi, b.y_lo, b.y_hi] for b in boxes]) if boxes else np.zeros((0, 4))


def _solid(polygons: list[Poly], shrink: float):
    """The polygons' union (each shrunk by `shrink`), prepared for hit tests; None when there are none."""
    if not polygons:
        return None
    solid = shapely.union_all([(p.inflate(-shrink) if shrink else p).geometry for p in polygons])
    shapely.prepare(solid)
    return solid


def _window_text(node: Node) -> str:
    return f"{node.hi:g} s" if math.isfinite(node.hi) else "the rest of the plan"


class _Grid:
    """The map (plus a band around it) in CELL squares: free cells and the start's component."""

    PAD = 1.5

    @classmethod
    def cells(cls, info: SpecInfo) -> int:
        b = info.bounds
        return math.ceil((b.x_hi - b.x_lo + 2 * cls.PAD) / CELL) * math.ceil((b.y_hi - b.y_lo + 2 * cls.PAD) / CELL)

    def __init__(self, info: SpecInfo) -> None:
        b = info.bounds
        pad = self.PAD
        self.xs = np.arange(b.x_lo - pad + CELL / 2, b.x_hi + pad, CELL)
        self.ys = np.arange(b.y_lo - pad + CELL / 2, b.y_hi + pad, CELL)
        self.gx, self.gy = np.meshgrid(self.xs, self.ys, indexing="ij")
        blocked = np.zeros(self.gx.shape, dtype=bool)
        for box in info.hard:  # closed regions: the seam between two touching obstacles is no passage
            if isinstance(box, Poly):
                blocked |= polygon_depth(box, self.gx, self.gy) >= 0
            else:
                blocked |= (self.gx >= box.x_lo) & (self.gx <= box.x_hi) & (self.gy >= box.y_lo) & (self.gy <= box.y_hi)
        labels, _ = ndimage.label(~blocked, structure=np.ones((3, 3)))
        i = int(np.clip(np.searchsorted(self.xs, info.start[0]), 0, len(self.xs) - 1))
        j = int(np.clip(np.searchsorted(self.ys, info.start[1]), 0, len(self.ys) - 1))
        start_label = labels[i, j]
        self.component = labels == start_label if start_label else ~blocked
        self._start_cell = (i, j)

    def _at_start_cell(self, requirement: Node) -> bool:
        """Whether the requirement holds (within a cell) at the start's own cell: one point, where a rule
        over every obstacle of a rocky field costs what the whole grid would."""
        i, j = self._start_cell
        x, y = self.gx[i : i + 1, j], self.gy[i : i + 1, j]
        return bool(state_value(requirement, x, y)[0] >= -CELL)

    def _cells(self, requirement: Node) -> np.ndarray:
        # a requirement met only on a boundary (rho = 0) still counts: accept cells within a cell of it
        return state_value(requirement, self.gx, self.gy) >= -CELL

    def cells_of(self, requirement: Node) -> tuple[np.ndarray, np.ndarray]:
        """Centres of the cells that stand for the requirement's region (every point of the region lies
        within half a cell's diagonal of one of them, for box-built requirements)."""
        mask = self._cells(requirement)
        return self.gx[mask], self.gy[mask]

    def anywhere(self, requirement: Node) -> bool:
        return self._at_start_cell(requirement) or bool(self._cells(requirement).any())

    def reachable(self, requirement: Node) -> bool:
        i, j = self._start_cell
        if self.component[i, j] and self._at_start_cell(requirement):
            return True
        return bool((self._cells(requirement) & self.component).any())
