"""Region predicates: what `in(Name)` means as STL.

- A box is the authors' conjunction of strict inequalities, parsed from its text
  `(x > x_min and x < x_max and y > y_min and y < y_max)`, so `in(Name)` and the written-out form are
  the same formula with the same robustness: min(x - x_min, x_max - x, y - y_min, y_max - y).
- A polygon is a `DistancePredicate`: the Euclidean distance from (x, y) to the polygon's boundary,
  positive strictly inside, negative outside, zero on the boundary. For a convex polygon this differs
  from the min-of-half-planes form only outside the region (it is the true distance there).
"""

from collections.abc import Callable, Mapping

import numpy as np
import shapely

from app.scenarios._schema import Region
from app.stl import DistancePredicate, Formula, parse


def signed_distance(geometry: shapely.Polygon) -> Callable[[Mapping[str, np.ndarray]], np.ndarray]:
    """`fn(signals) -> ndarray`: signed distance of each (x, y) sample to `geometry`, positive inside."""
    boundary = geometry.boundary
    shapely.prepare(geometry)
    shapely.prepare(boundary)

    def distance(signals: Mapping[str, np.ndarray]) -> np.ndarray:
        x = np.asarray(signals["x"], dtype=float)
        y = np.asarray(signals["y"], dtype=float)
        unsigned = shapely.distance(boundary, shapely.points(x, y))
        inside = shapely.contains_xy(geometry, x, y)
        return np.where(inside, unsigned, -unsigned)

    return distance


def region_formula(region: Region) -> Formula:
    """The formula `in(region.name)` stands for."""
    if region.box is not None:
        return parse(region.box.inequality_text())
    return DistancePredicate(region.name, signed_distance(region.geometry))
