"""A valid scenario document for the scenario tests to write into a folder and break."""

VALID = {
    "name": "lab",
    "title": "Lab",
    "bounds": [0, 4, 0, 3],
    "robot": {"kind": "unicycle", "dt": 0.1, "v_max": 1.0, "w_max": 2.0, "start": {"x": 0.5, "y": 0.5}},
    "regions": [
        {"name": "Bench", "kind": "room", "colour": "blue", "box": [1, 2, 1, 2]},
        {"name": "Pillar", "kind": "obstacle", "colour": "gray", "box": [2.5, 3, 0, 1]},
        {"name": "Nook", "kind": "goal", "colour": "green", "polygon": [[3, 2], [4, 2], [4, 3], [3, 3]]},
    ],
    "rules": [{"name": "avoid_pillar", "description": "never touch the pillar", "stl": "always not in(Pillar)"}],
}
