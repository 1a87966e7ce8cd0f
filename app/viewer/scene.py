"""Drawing on a viser scene (the server's or one client's): the map, an attempt's path, the robot.

Node names (stable, tests look them up): `/map/ground`, `/map/grid`, `/map/bounds`,
`/map/regions/<Name>`, `/map/outlines/<Name>` (goal-type regions), `/map/labels` (a frame) with
`/map/labels/<Name>` (not for walls along the map's sides, nor, on a map with more than
`MAX_SOLID_LABELS` walls and obstacles, for those smaller than a twentieth of the map), `/map/scale/bar` and `/map/scale/label` (a metre scale),
`/path/line`, `/path/waypoints/<i>`, `/path/start` and `/path/end` (discs) with `/path/labels/start` and
`/path/labels/end`, `/robot` (a frame; its x axis is the heading) with `/robot/body` and `/robot/nose`,
`/violations/<i>/marker` and `/violations/<i>/label` (worst first).
The map is z = 0 seen from above; walls and obstacles stand up as dark blocks, every other region is a
thin translucent tile in its own colour; goal-type regions (goal, key, charger) get a solid outline.
Nothing assumes a map's size: the grid, the scale bar and the markers (robot, waypoints, start and end,
violations) are sized from the map's span (`grid_steps`, `marker_scale`); labels keep a screen size.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from viser import SceneApi

from app.scenarios import SOLID_KINDS, Region, Scenario
from app.viewer.replay import Track, Violation

COLOURS: dict[str, tuple[int, int, int]] = {
    "yellow": (240, 200, 40), "green": (60, 170, 80), "pink": (240, 140, 190), "deepblue": (40, 60, 160),
    "blue": (70, 130, 230), "cyan": (60, 200, 220), "purple": (150, 90, 200), "red": (220, 60, 60),
    "gray": (110, 110, 115), "grey": (110, 110, 115), "orange": (245, 150, 40), "magenta": (215, 50, 180),
    "black": (30, 30, 30), "white": (245, 245, 245), "brown": (150, 100, 60),
}
_FALLBACK = (150, 150, 150)
GOAL_KINDS = frozenset({"goal", "key", "charger"})

MAX_SOLID_LABELS = 12  # more walls and obstacles than this (a rocky field): their names would bury the map
_MARKER_SPAN = 10.0  # markers have their base size on a map of this span (metres), in proportion on others

# Heights on a 10 m map; like the markers they scale with the map (`marker_scale`), so that the top-down
# camera's parallax between the floor and the path stays as small on a 2 m table as on a 120 m campus.
_TILE = 0.02  # thickness of a floor tile (room, door, goal ...)
_SOLID = 0.35  # height of a wall or obstacle block
_PATH_Z = 0.45  # paths float above the blocks so nothing hides them


def colour_of(region: Region) -> tuple[int, int, int]:
    rgb = COLOURS.get(region.colour.lower(), _FALLBACK)
    if region.kind in SOLID_KINDS:
        return tuple(int(c * 0.55) for c in rgb)  # type: ignore[return-value]
    return rgb


def _tile_height(region: Region, scale: float) -> tuple[float, float]:
    """(thickness, z of the top) by kind: doors over rooms, goal-type regions over doors, blocks tallest."""
    if region.kind in SOLID_KINDS:
        return _SOLID * scale, _SOLID * scale
    level = {"room": 1, "door": 2}.get(region.kind, 3)
    return _TILE * scale, level * _TILE * scale


def span_of(scenario: Scenario) -> float:
    b = scenario.bounds
    return max(b.x_max - b.x_min, b.y_max - b.y_min)


def grid_steps(span: float) -> tuple[float, float]:
    """(cell, section) of the floor grid: bold lines a scale bar's length apart (about a tenth of the map's
    span: 1 m on a 10 m map, 20 m on a 120 m one), thin lines halfway between."""
    section = scale_length(span)
    return section / 2, section


def marker_scale(scenario: Scenario) -> float:
    """The markers' size on this map relative to their base size (a 0.3 m robot disc on a 10 m map): in
    proportion to the map's span, so they stay visible on a 120 m campus and small on a 2 m table."""
    return span_of(scenario) / _MARKER_SPAN


def draw_map(scene: SceneApi, scenario: Scenario) -> None:
    """Bounds, grid, every region with its label. Replaces a previous map."""
    scene.remove_by_name("/map")
    b = scenario.bounds
    width, height = b.x_max - b.x_min, b.y_max - b.y_min
    span = max(width, height)
    centre = ((b.x_min + b.x_max) / 2, (b.y_min + b.y_max) / 2)
    scale = marker_scale(scenario)  # line widths are in metres: in proportion to the map, like the markers
    scene.add_box(
        "/map/ground", color=(250, 250, 247), dimensions=(width, height, 0.01 * scale),
        position=(centre[0], centre[1], -0.01 * scale), cast_shadow=False,
    )
    cell, section = grid_steps(span)
    scene.add_grid(
        "/map/grid", width=width, height=height, plane="xy", cell_size=cell, section_size=section,
        cell_color=(215, 215, 215), section_color=(170, 170, 170), position=(centre[0], centre[1], 0.0),
        shadow_opacity=0.0,
    )
    corners = np.array([[b.x_min, b.y_min], [b.x_max, b.y_min], [b.x_max, b.y_max], [b.x_min, b.y_max]])
    scene.add_line_segments(
        "/map/bounds", _closed_segments(corners, 0.005 * scale), colors=(40, 40, 40), thickness=0.05 * scale,
    )
    scene.add_frame("/map/labels", show_axes=False)  # a handle of their own: `nudge_labels` moves it
    solids = [r for r in scenario.regions if r.kind in SOLID_KINDS and not _is_outer_wall(r, b)]
    for region in scenario.regions:
        named = region.kind not in SOLID_KINDS or len(solids) <= MAX_SOLID_LABELS or _extent(region) >= 0.05 * span
        _draw_region(scene, region, scale, labelled=named and not _is_outer_wall(region, b))
    _draw_scale_bar(scene, b.x_min, b.y_min, span, scale)


def _extent(region: Region) -> float:
    x0, y0, x1, y1 = region.geometry.bounds
    return max(x1 - x0, y1 - y0)


def nudge_labels(scene: SceneApi, step: int) -> None:
    """Move the labels' frame by a tenth of a millimetre up or down (`step` even or odd): a change the
    browser must draw a frame for, so labels whose glyphs were still being prepared when the map
    arrived show without waiting for the user to move the mouse."""
    labels = scene.get_handle_by_name("/map/labels")
    if labels is not None:
        labels.position = (0.0, 0.0, 1e-4 * (step % 2))


def _is_outer_wall(region: Region, bounds) -> bool:
    """A wall or obstacle lying along one side of the map (a label there names nothing a user needs)."""
    if region.kind not in SOLID_KINDS:
        return False
    x0, y0, x1, y1 = region.geometry.bounds
    thin = 0.05 * max(bounds.x_max - bounds.x_min, bounds.y_max - bounds.y_min)
    along_x = x1 - x0 >= 0.9 * (bounds.x_max - bounds.x_min) and y1 - y0 <= thin and (
        y0 <= bounds.y_min + thin or y1 >= bounds.y_max - thin)
    along_y = y1 - y0 >= 0.9 * (bounds.y_max - bounds.y_min) and x1 - x0 <= thin and (
        x0 <= bounds.x_min + thin or x1 >= bounds.x_max - thin)
    return along_x or along_y


def scale_length(span: float) -> float:
    """A round length (1, 2 or 5 times a power of ten metres) about a tenth of the map's span."""
    power = 10.0 ** math.floor(math.log10(max(span, 1e-9) / 10))
    return next(step * power for step in (1, 2, 5, 10) if step * power >= span / 10)


def _draw_scale_bar(scene: SceneApi, x0: float, y0: float, span: float, scale: float) -> None:
    """A bar of `scale_length` metres with end ticks just below the map's lower left corner."""
    length = scale_length(span)
    y = y0 - 0.04 * span
    tick = 0.015 * span
    segments = np.array([
        [[x0, y, 0.0], [x0 + length, y, 0.0]],
        [[x0, y - tick, 0.0], [x0, y + tick, 0.0]],
        [[x0 + length, y - tick, 0.0], [x0 + length, y + tick, 0.0]],
    ])
    scene.add_line_segments("/map/scale/bar", segments, colors=(30, 30, 30), thickness=0.06 * scale)
    scene.add_label("/map/scale/label", f"{length:g} m", position=(x0 + length + 0.03 * span, y, 0.0),
                    anchor="center-left", font_screen_scale=1.0)


def _draw_region(scene: SceneApi, region: Region, scale: float, labelled: bool = True) -> None:
    rgb = colour_of(region)
    thickness, top = _tile_height(region, scale)
    solid = region.kind in SOLID_KINDS
    opacity = None if solid else (0.45 if region.kind == "room" else 0.8)
    name = f"/map/regions/{region.name}"
    if region.box is not None:
        box = region.box
        scene.add_box(
            name, color=rgb, dimensions=(box.x_max - box.x_min, box.y_max - box.y_min, thickness),
            position=(*box.centre, top - thickness / 2), opacity=opacity, cast_shadow=False,
        )
        outline = np.array([[box.x_min, box.y_min], [box.x_max, box.y_min], [box.x_max, box.y_max],
                            [box.x_min, box.y_max]])
    else:
        vertices, faces = _prism(region.geometry, top - thickness, top)
        scene.add_mesh_simple(name, vertices, faces, color=rgb, opacity=opacity, side="double", cast_shadow=False)
        outline = np.asarray(region.geometry.exterior.coords[:-1], dtype=float)
    if region.kind in GOAL_KINDS:
        darker = (int(rgb[0] * 0.7), int(rgb[1] * 0.7), int(rgb[2] * 0.7))
        # a sibling, not a child: a child's points would be relative to the tile's centre
        scene.add_line_segments(f"/map/outlines/{region.name}", _closed_segments(outline, top + 0.005 * scale),
                                colors=darker, thickness=0.06 * scale)
    if not labelled:
        return
    x, y = region.centre
    scene.add_label(
        f"/map/labels/{region.name}", region.name, position=(x, y, top + 0.05 * scale), anchor="center-center",
        font_screen_scale=0.8 if solid else 1.0,
    )


def _closed_segments(points: np.ndarray, z: float) -> np.ndarray:
    ring = np.vstack([points, points[:1]])
    xyz = np.column_stack([ring, np.full(len(ring), z)])
    return np.stack([xyz[:-1], xyz[1:]], axis=1)


def _prism(polygon: shapely.Polygon, z0: float, z1: float) -> tuple[np.ndarray, np.ndarray]:
    """A polygon extruded from z0 to z1: constrained triangulation for the caps, quads for the sides."""
    triangles = [t for t in shapely.constrained_delaunay_triangles(polygon).geoms]
    vertices: list[tuple[float, float, float]] = []
    faces: list[tuple[int, int, int]] = []
    for z in (z0, z1):
        for triangle in triangles:
            base = len(vertices)
            vertices.extend((x, y, z) for x, y in list(triangle.exterior.coords)[:3])
            faces.append((base, base + 1, base + 2))
    ring = list(polygon.exterior.coords)[:-1]
    for (ax, ay), (bx, by) in zip(ring, ring[1:] + ring[:1]):
        base = len(vertices)
        vertices.extend([(ax, ay, z0), (bx, by, z0), (bx, by, z1), (ax, ay, z1)])
        faces.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])
    return np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.uint32)


def draw_track(scene: SceneApi, track: Track | None, scale: float = 1.0) -> None:
    """The attempt's path coloured by progress (dark = start, bright = end), its waypoints, and discs at
    its start (green) and end (red); the end's label says when the robot arrives there and, when it then
    waits, how long it holds."""
    scene.remove_by_name("/path")
    if track is None or len(track.xy) < 1:
        return
    if len(track.xy) >= 2:
        segments = np.concatenate([track.segments(), np.full((len(track.xy) - 1, 2, 1), _PATH_Z * scale)], axis=2)
        colours = np.repeat(track.segment_colours()[:, None, :], 2, axis=1)
        scene.add_line_segments("/path/line", segments, colors=colours, thickness=0.13 * scale)
    if track.kind != "trajectory":
        for i, (x, y) in enumerate(track.corners):
            scene.add_icosphere(f"/path/waypoints/{i}", radius=0.1 * scale, color=(30, 30, 30),
                                position=(float(x), float(y), _PATH_Z * scale), cast_shadow=False)
    (x0, y0), (x1, y1) = track.xy[0], track.xy[-1]
    for name, (x, y), colour, text in (
        ("start", (x0, y0), (40, 170, 70), "start"),
        ("end", (x1, y1), (200, 40, 40), end_text(track)),
    ):
        scene.add_cylinder(f"/path/{name}", radius=0.22 * scale, height=0.04 * scale, color=colour, cast_shadow=False,
                           position=(float(x), float(y), (_PATH_Z - 0.02) * scale))
        scene.add_label(f"/path/labels/{name}", text, position=(float(x), float(y) - 0.35 * scale, (_PATH_Z + 0.1) * scale),
                        anchor="top-center", font_screen_scale=0.8)


def end_text(track: Track) -> str:
    """The end marker's words: "end, t = 6.00 s", or "end at t = 5.00 s, holds to 25.00 s"."""
    settled = track.settled_at()
    if track.kind == "waypoints" or track.duration - settled < 0.5:
        return f"end, t = {track.duration:.2f} s" if track.kind != "waypoints" else "end"
    return f"end at t = {settled:.2f} s, holds to {track.duration:.2f} s"


def draw_robot(scene: SceneApi, scale: float = 1.0) -> None:
    """The robot marker: a frame whose x axis is the heading, a disc and a nose pointing forward."""
    scene.remove_by_name("/robot")
    scene.add_frame("/robot", show_axes=True, axes_length=0.5 * scale, axes_radius=0.03 * scale,
                    position=(0, 0, (_PATH_Z + 0.05) * scale), visible=False)  # `place_robot` shows it
    scene.add_cylinder("/robot/body", radius=0.3 * scale, height=0.1 * scale, color=(250, 110, 20), cast_shadow=False)
    scene.add_box("/robot/nose", color=(150, 30, 10), dimensions=(0.5 * scale, 0.14 * scale, 0.12 * scale),
                  position=(0.3 * scale, 0.0, 0.1 * scale), cast_shadow=False)


def place_robot(scene: SceneApi, x: float, y: float, theta: float, visible: bool = True) -> None:
    robot = scene.get_handle_by_name("/robot")
    if robot is None:
        return
    robot.position = (x, y, float(robot.position[2]))  # its height: as `draw_robot` set it for the map
    robot.wxyz = heading_quaternion(theta)
    robot.visible = visible


def heading_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Rotation about +z by theta, as (w, x, y, z)."""
    return (math.cos(theta / 2), 0.0, 0.0, math.sin(theta / 2))


def draw_violations(scene: SceneApi, violations: Sequence[Violation], scale: float = 1.0) -> None:
    """A red marker where each failing clause fails, labelled with the clause and the moment."""
    scene.remove_by_name("/violations")
    for i, violation in enumerate(violations):
        scene.add_icosphere(f"/violations/{i}/marker", radius=(0.2 if i == 0 else 0.14) * scale, color=(230, 20, 20),
                            opacity=0.85, position=(violation.x, violation.y, (_PATH_Z + 0.02) * scale), cast_shadow=False)
        scene.add_label(f"/violations/{i}/label", violation.label,
                        position=(violation.x, violation.y + 0.25 * scale, (_PATH_Z + 0.3) * scale), anchor="bottom-center")


# the side panel at viser's "large" control width (24 em of 16 px) and its margins, on the right
PANEL_PX = 24 * 16 + 2 * 16


def camera_for(
    scenario: Scenario, *, width_px: int, height_px: int, fov: float = math.radians(50), panel_px: int = PANEL_PX,
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(position, look_at) of a top-down view (+y up on screen) fitting the map, scale bar included, into
    the part of a `width_px` x `height_px` canvas left of the side panel; `fov` is the vertical field of view."""
    b = scenario.bounds
    span = max(b.x_max - b.x_min, b.y_max - b.y_min)
    margin = 0.06 * span  # around the map, and room for the scale bar below it
    x0, x1, y0, y1 = b.x_min - margin, b.x_max + margin, b.y_min - 2 * margin, b.y_max + margin
    free_px = max(width_px - panel_px, 0.4 * width_px)  # a narrow window: the map may pass under the panel
    per_px_for_height = (y1 - y0) / height_px
    per_px_for_width = (x1 - x0) / free_px
    metres_per_px = max(per_px_for_height, per_px_for_width)
    height = metres_per_px * height_px / (2 * math.tan(fov / 2))  # the camera's height above the map
    # the map's centre sits in the middle of the free part: left of the canvas centre by half the panel
    shift = (width_px - free_px) / 2 * metres_per_px
    cx, cy = (x0 + x1) / 2 + shift, (y0 + y1) / 2
    return (cx, cy - 1e-3 * span, height), (cx, cy, 0.0)
