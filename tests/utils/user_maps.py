"""Maps invented for the tests of user scenarios (none is a built-in's shape): polygonal rooms, a
polygonal pillar, a wall with a glass door that opens with a badge, and a robot with other limits."""

import copy

import yaml

OFFICE = {
    "name": "office",
    "title": "Office floor",
    "description": "A lobby and a meeting room drawn as polygons, a pillar, and a wall with a glass door.",
    "bounds": [0, 12, 0, 8],
    "robot": {"kind": "unicycle", "dt": 0.1, "v_max": 1.5, "w_max": 2.0, "start": {"x": 1.0, "y": 1.0, "theta": 0.0}},
    "regions": [
        {"name": "Lobby", "kind": "room", "colour": "yellow", "polygon": [[0.5, 0.5], [4, 0.5], [4, 3], [2, 3.5], [0.5, 3]]},
        {"name": "MeetingRoom", "kind": "room", "colour": "blue",
         "polygon": [[7, 5], [11, 5], [11, 7.5], [8, 7.5], [7, 6.5]]},
        {"name": "Kitchenette", "kind": "goal", "colour": "green", "polygon": [[9, 1], [11.5, 1], [11.5, 3.5]]},
        {"name": "Pillar", "kind": "obstacle", "colour": "gray",
         "polygon": [[5.4, 2.5], [5.7, 2.0], [6.3, 2.0], [6.6, 2.5], [6.3, 3.0], [5.7, 3.0]]},
        {"name": "WallA", "kind": "wall", "colour": "gray", "box": [5.9, 6.1, 5.8, 8]},
        {"name": "GlassDoor", "kind": "door", "colour": "cyan", "box": [5.9, 6.1, 5.0, 5.8]},
        {"name": "Badge", "kind": "key", "colour": "red", "box": [2.5, 3.2, 5.0, 5.7]},
    ],
    "rules": [
        {"name": "avoid_pillar", "description": "never touch the pillar", "stl": "always (not in(Pillar))"},
        {"name": "no_wall_contact", "description": "never touch the wall", "stl": "always (not in(WallA))"},
        {"name": "door_needs_badge", "description": "cross the glass door only after the badge",
         "stl": "((not in(GlassDoor)) until in(Badge)) or always (not in(GlassDoor))"},
    ],
}


def office(**changes) -> dict:
    """A deep copy of OFFICE with top-level `changes`."""
    return {**copy.deepcopy(OFFICE), **changes}


def as_yaml(document: dict) -> bytes:
    return yaml.safe_dump(document, sort_keys=False).encode()


def _changed(change) -> dict:
    document = office()
    change(document)
    return document


def _region(document: dict, name: str) -> dict:
    return next(region for region in document["regions"] if region["name"] == name)


# (what is wrong, the document, problem type, field path, words the refusal must contain, the setting named)
REFUSALS = [
    ("a region outside the bounds",
     _changed(lambda d: _region(d, "Kitchenette").update(polygon=[[9, 1], [12.5, 1], [11.5, 3.5]])),
     "region-outside-bounds", "regions[2].polygon", "reaches outside the map bounds (0, 12, 0, 8)", None),
    ("a polygon that is not simple",
     _changed(lambda d: _region(d, "MeetingRoom").update(polygon=[[7, 5], [11, 7.5], [11, 5], [7, 7.5]])),
     "polygon-not-simple", "regions[1].polygon", "the polygon is not simple (Self-intersection[9 6.25])", None),
    ("an unknown kind",
     _changed(lambda d: _region(d, "Lobby").update(kind="lava")),
     "unknown-region-kind", "regions[0].kind", "unknown kind 'lava'; a region's kind is one of room, wall", None),
    ("a region name used twice",
     _changed(lambda d: d["regions"].append({"name": "Lobby", "kind": "room", "colour": "red", "box": [0, 1, 6, 7]})),
     "duplicate-name", "regions[7].name", "duplicate region name", None),
    ("a name clashing with a built-in",
     office(name="household"),
     "scenario-name-taken", "name", "'household' is the name of a built-in scenario", None),
    ("a rule that does not parse",
     _changed(lambda d: d["rules"][0].update(stl="always (not in(Pillar)")),
     "rule-syntax-error", "rules[0].stl", "the rule 'avoid_pillar' does not parse", None),
    ("a rule naming an unknown region",
     _changed(lambda d: d["rules"][1].update(stl="always (not in(WallB))")),
     "rule-unknown-region", "rules[1].stl", "unknown region 'WallB'", None),
    ("a start inside an obstacle",
     _changed(lambda d: d["robot"].update(start={"x": 6.0, "y": 2.5, "theta": 0.0})),
     "start-blocked", "robot.start", "lies inside the obstacle 'Pillar' (regions[3])", None),
    ("a start inside a wall",
     _changed(lambda d: d["robot"].update(start={"x": 6.0, "y": 7.0, "theta": 0.0})),
     "start-blocked", "robot.start", "lies inside the wall 'WallA' (regions[4])", None),
    ("a door without its key",
     _changed(lambda d: d.update(rules=d["rules"][:2])),
     "door-without-key", "regions[5]", "the door 'GlassDoor' has no key", None),
    ("robot speed over the operator's bound",
     _changed(lambda d: d["robot"].update(v_max=25.0)),
     "robot-limit-out-of-bounds", "robot.v_max", "v_max = 25 m/s is more than this service plans for", "T3_MAX_ROBOT_V_MAX"),
    ("robot time step under the operator's bound",
     _changed(lambda d: d["robot"].update(dt=0.001)),
     "robot-limit-out-of-bounds", "robot.dt", "dt = 0.001 s is less than this service plans for", "T3_MIN_ROBOT_DT"),
    ("too many regions",
     _changed(lambda d: d["regions"].extend(
         {"name": f"Crate{i}", "kind": "obstacle", "colour": "gray", "box": [i * 0.1, i * 0.1 + 0.05, 7.5, 7.6]}
         for i in range(60))),
     "scenario-over-limit", "regions", "67 regions, more than this service accepts (64", "T3_MAX_SCENARIO_REGIONS"),
    ("a polygon with too many vertices",
     _changed(lambda d: _region(d, "Lobby").update(polygon=[[1 + 0.5 * __import__("math").cos(k / 100), 1.5 + 0.5 * __import__("math").sin(k / 100)] for k in range(629)])),
     "scenario-over-limit", "regions[0].polygon", "629 vertices, more than this service accepts (128", "T3_MAX_POLYGON_VERTICES"),
    ("a rule looking further ahead than plans may",
     _changed(lambda d: d["rules"][0].update(stl="always[0,5000] (not in(Pillar))")),
     "scenario-over-limit", "rules[0].stl", "looks 5000 s ahead, more than this service plans for (1000 s",
     "T3_MAX_HORIZON_S"),
    ("a map too large",
     office(bounds=[0, 500, 0, 8]),
     "scenario-over-limit", "bounds", "a side of 500 m, longer than this service accepts (200 m", "T3_MAX_MAP_SIZE_M"),
]
