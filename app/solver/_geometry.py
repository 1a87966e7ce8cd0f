"""Shortest paths among box and polygon obstacles (a visibility graph on inflated corners) and deep points.

`shortest_paths` is the solver's one shortest-path search (Dijkstra on a matrix of edge lengths):
`PathPlanner` runs it on its visibility graph, the proofs (`app.solver._proofs`) on theirs.

Obstacles are inflated by a clearance margin by the caller (boxes stay boxes, polygons are grown with
mitred corners); the path's corners are corners of inflated obstacles, so the path keeps at least that
clearance from every obstacle and stays inside the map shrunk by the same margin. An obstacle that
contains an end point is left out (the path must start or end there anyway). Boxes are tested with a
vectorised slab test, polygons with shapely on the segments.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

from app.solver._ir import Box, Poly, Shape, pole_of_inaccessibility

Point = tuple[float, float]


def shortest_paths(
    lengths: np.ndarray, source: int = 0, target: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra from node `source` over the graph whose edge i -> j is `lengths[i, j]` long (np.inf: no
    edge): each node's distance (np.inf where unreachable) and its predecessor on a shortest path (-1 for
    the source and for unreachable nodes). With a `target` it stops once the target's distance is final
    (other nodes' may not be). Visibility graphs are dense, so each step relaxes a whole row at once; of
    equally near nodes the lowest-numbered is settled first, and an equally short path never replaces
    the one found first."""
    n = len(lengths)
    distance = np.full(n, np.inf)
    distance[source] = 0.0
    predecessor = np.full(n, -1)
    settled = np.zeros(n, dtype=bool)
    for _ in range(n):
        node = int(np.argmin(np.where(settled, np.inf, distance)))
        if settled[node] or not math.isfinite(distance[node]) or node == target:
            break
        settled[node] = True
        through = distance[node] + lengths[node]
        shorter = (through < distance - 1e-12) & ~settled
        distance[shorter] = through[shorter]
        predecessor[shorter] = node
    return distance, predecessor


def segments_hit(p: np.ndarray, q: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """hit[i, j]: segment i (p[i] -> q[i]) passes through the open interior of box j (slab test)."""
    if len(boxes) == 0:
        return np.zeros((len(p), 0), dtype=bool)
    d = (q - p)[:, None, :]  # (S, 1, 2)
    lo = np.stack([boxes[:, 0], boxes[:, 2]], axis=1)[None, :, :]  # (1, B, 2)
    hi = np.stack([boxes[:, 1], boxes[:, 3]], axis=1)[None, :, :]
    origin = p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origin) / d
        t2 = (hi - origin) / d
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    parallel = np.abs(d) < 1e-12
    inside_slab = (origin > lo + 1e-9) & (origin < hi - 1e-9)
    tmin = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), tmin)
    tmax = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), tmax)
    enter = np.maximum(tmin.max(axis=2), 0.0)
    leave = np.minimum(tmax.min(axis=2), 1.0)
    return leave - enter > 1e-9


_CORNER_OFFSET = 1e-6  # graph corners sit this far outside their obstacle, so legs may touch its boundary
SOLID_SHRINK = 1e-7  # a polygon's solid part for hit tests: its open interior, give or take this


class _Polygons:
    """Polygon obstacles: which segments pass through their interiors, which points lie inside."""

    def __init__(self, polys: list[Poly]) -> None:
        self.polys = polys
        self.solids = [p.inflate(-SOLID_SHRINK).geometry for p in polys]
        self.corners = [
            np.array(p.inflate(_CORNER_OFFSET).vertices(), dtype=float).reshape(-1, 2) for p in polys
        ]
        self._unions: dict[bytes, shapely.Geometry] = {}

    def __len__(self) -> int:
        return len(self.polys)

    def solid(self, keep: np.ndarray) -> shapely.Geometry | None:
        if not keep.any():
            return None
        key = np.packbits(keep).tobytes()
        found = self._unions.get(key)
        if found is None:
            found = shapely.union_all([g for g, k in zip(self.solids, keep) if k])
            shapely.prepare(found)
            self._unions[key] = found
        return found

    def holding(self, points: np.ndarray) -> np.ndarray:
        """holds[j]: polygon j contains one of the points (strictly inside)."""
        if not self.polys:
            return np.zeros(0, dtype=bool)
        return np.array([bool(shapely.contains_xy(g, points[:, 0], points[:, 1]).any()) for g in self.solids])


def polygons_hit(p: np.ndarray, q: np.ndarray, solid: shapely.Geometry | None) -> np.ndarray:
    """hit[i]: segment i (p[i] -> q[i]) passes through the (shrunk) polygon obstacles' interior."""
    if solid is None or len(p) == 0:
        return np.zeros(len(p), dtype=bool)
    lines = shapely.linestrings(np.stack([p, q], axis=1))
    return shapely.intersects(solid, lines)


class PathPlanner:
    """Visibility-graph shortest paths inside `bounds` (shrunk by `margin`) among inflated obstacles."""

    def __init__(self, bounds: Box, obstacles: list[Shape], margin: float) -> None:
        """`obstacles` (boxes and polygons) are already inflated by the caller; `margin` keeps corners off
        the map edge."""
        self.bounds = bounds
        self.margin = margin
        inflated = [b.clip(bounds, pad=1.0) for b in obstacles if isinstance(b, Box)]
        self.boxes = np.array([[b.x_lo, b.x_hi, b.y_lo, b.y_hi] for b in inflated]) if inflated else np.zeros((0, 4))
        self.polygons = _Polygons([p for p in obstacles if isinstance(p, Poly) and not p.empty])
        self._graphs: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def _hit(self, p: np.ndarray, q: np.ndarray, boxes: np.ndarray, solid) -> np.ndarray:
        return segments_hit(p, q, boxes).any(axis=1) | polygons_hit(p, q, solid)

    @staticmethod
    def _inside(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
        if len(boxes) == 0:
            return np.zeros(len(points), dtype=bool)
        x = points[:, 0:1]
        y = points[:, 1:2]
        return np.any((x > boxes[:, 0]) & (x < boxes[:, 1]) & (y > boxes[:, 2]) & (y < boxes[:, 3]), axis=1)

    def _graph(self, keep: np.ndarray, keep_polys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corners of the kept obstacles and the lengths of the free segments between them (np.inf where an
        obstacle is in the way), cached per obstacle subset."""
        key = np.packbits(keep).tobytes() + bytes([len(keep) % 256]) + b"|" + np.packbits(keep_polys).tobytes()
        cached = self._graphs.get(key)
        if cached is not None:
            return cached
        boxes = self.boxes[keep]
        solid = self.polygons.solid(keep_polys)
        inner = self.bounds.inflate(-self.margin)
        eps = 1e-6
        corners = []
        for x_lo, x_hi, y_lo, y_hi in boxes.tolist():
            for cx in (x_lo - eps, x_hi + eps):
                for cy in (y_lo - eps, y_hi + eps):
                    if inner.x_lo <= cx <= inner.x_hi and inner.y_lo <= cy <= inner.y_hi:
                        corners.append((cx, cy))
        for vertices, kept in zip(self.polygons.corners, keep_polys):
            if kept:
                corners.extend(
                    (cx, cy) for cx, cy in vertices.tolist()
                    if inner.x_lo <= cx <= inner.x_hi and inner.y_lo <= cy <= inner.y_hi
                )
        points = np.array(corners) if corners else np.zeros((0, 2))
        if len(points):
            points = points[~self._inside(points, boxes)]
        if len(points) and solid is not None:
            points = points[~shapely.contains_xy(solid, points[:, 0], points[:, 1])]
        n = len(points)
        lengths = np.full((n, n), np.inf)
        if n > 1:
            ii, jj = np.triu_indices(n, 1)
            free = ~self._hit(points[ii], points[jj], boxes, solid)
            ii, jj = ii[free], jj[free]
            lengths[ii, jj] = lengths[jj, ii] = np.linalg.norm(points[ii] - points[jj], axis=1)
        self._graphs[key] = (points, lengths)
        return self._graphs[key]

    def path(self, start: Point, goal: Point) -> list[Point] | None:
        """Corners of a shortest path start -> goal (both included), or None when there is none."""
        ends = np.array([start, goal], dtype=float)
        if len(self.boxes):
            holds_end = np.any(
                (ends[:, 0:1] > self.boxes[:, 0]) & (ends[:, 0:1] < self.boxes[:, 1])
                & (ends[:, 1:2] > self.boxes[:, 2]) & (ends[:, 1:2] < self.boxes[:, 3]),
                axis=0,
            )
            keep = ~holds_end
        else:
            keep = np.zeros(0, dtype=bool)
        keep_polys = ~self.polygons.holding(ends)
        boxes = self.boxes[keep]
        solid = self.polygons.solid(keep_polys)
        if not self._hit(ends[0:1], ends[1:2], boxes, solid).any():
            return [start, goal]
        corners, corner_lengths = self._graph(keep, keep_polys)
        n = len(corners)
        if n == 0:
            return None
        from_start = ~self._hit(np.repeat(ends[0:1], n, axis=0), corners, boxes, solid)
        to_goal = ~self._hit(corners, np.repeat(ends[1:2], n, axis=0), boxes, solid)
        # nodes: 0 = start, 1..n = corners, n+1 = goal
        lengths = np.full((n + 2, n + 2), np.inf)
        lengths[1 : n + 1, 1 : n + 1] = corner_lengths
        lengths[0, 1 : n + 1] = np.where(from_start, np.linalg.norm(corners - ends[0], axis=1), np.inf)
        lengths[1 : n + 1, n + 1] = np.where(to_goal, np.linalg.norm(corners - ends[1], axis=1), np.inf)
        distance, predecessor = shortest_paths(lengths, target=n + 1)
        if not math.isfinite(distance[n + 1]):
            return None
        order = [n + 1]
        while order[-1] != 0:
            order.append(int(predecessor[order[-1]]))
        order.reverse()
        path: list[Point] = []
        for v in order:
            if v == 0:
                path.append(start)
            elif v == n + 1:
                path.append(goal)
            else:
                path.append((float(corners[v - 1, 0]), float(corners[v - 1, 1])))
        return path


def deep_point(target: Shape, bounds: Box, avoid: list[Shape], resolution: int = 9) -> tuple[Point, float]:
    """The point of `target` (clipped to the map) farthest inside it and from the `avoid` regions."""
    if isinstance(target, Poly):
        return _deep_point_in_polygon(target, bounds, avoid, resolution)
    region = target.clip(bounds)
    if region.empty:
        return region.centre, -math.inf
    xs = np.linspace(region.x_lo, region.x_hi, resolution + 2)[1:-1]
    ys = np.linspace(region.y_lo, region.y_hi, resolution + 2)[1:-1]
    grid_x, grid_y = np.meshgrid(xs, ys)
    gx = grid_x.ravel()
    gy = grid_y.ravel()
    depth = np.minimum.reduce([gx - region.x_lo, region.x_hi - gx, gy - region.y_lo, region.y_hi - gy])
    # (the region is clipped to the map, so its depth also keeps the point off the map edge)
    return _deepest(gx, gy, depth, avoid, region.centre)


def _deep_point_in_polygon(target: Poly, bounds: Box, avoid: list[Shape], resolution: int) -> tuple[Point, float]:
    """`deep_point` for a polygon: a grid over its bounding box (twice as fine: part of it lies outside)
    and its pole of inaccessibility, scored by depth inside it and inside the map."""
    region = target.clip(bounds)
    if region.empty:
        return region.centre, -math.inf
    x_lo, y_lo, x_hi, y_hi = region.geometry.bounds
    count = 2 * resolution + 1
    xs = np.linspace(x_lo, x_hi, count + 2)[1:-1]
    ys = np.linspace(y_lo, y_hi, count + 2)[1:-1]
    grid_x, grid_y = np.meshgrid(xs, ys)
    pole = pole_of_inaccessibility(region.geometry)
    gx = np.append(grid_x.ravel(), pole[0])
    gy = np.append(grid_y.ravel(), pole[1])
    depth = np.minimum.reduce(
        [region.depth_many(gx, gy), gx - bounds.x_lo, bounds.x_hi - gx, gy - bounds.y_lo, bounds.y_hi - gy]
    )
    inside = depth > 0
    if not inside.any():
        return pole, -math.inf
    return _deepest(gx[inside], gy[inside], depth[inside], avoid, pole)


def _deepest(gx: np.ndarray, gy: np.ndarray, depth: np.ndarray, avoid: list[Shape], centre: Point) -> tuple[Point, float]:
    score = depth.copy()
    for shape in avoid:
        if isinstance(shape, Poly):
            outside = -shape.depth_many(gx, gy)  # > 0 outside: the distance to the polygon
        else:
            outside = np.maximum.reduce(
                [shape.x_lo - gx, gx - shape.x_hi, shape.y_lo - gy, gy - shape.y_hi]
            )  # > 0 outside (Chebyshev-style clearance)
        score = np.minimum(score, outside)
    best = int(np.argmax(score - 1e-3 * np.hypot(gx - centre[0], gy - centre[1])))
    return (float(gx[best]), float(gy[best])), float(score[best])
