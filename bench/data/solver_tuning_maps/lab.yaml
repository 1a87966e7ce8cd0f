# Tuning map for the solver (not a held-out map): polygonal rooms, a polygonal obstacle, a wall with a
# narrow doorway, a polygonal key and door.
name: lab
title: Lab (solver tuning)
bounds: [0, 12, 0, 10]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 2.0
  w_max: 3.0
  start: {x: 1.5, y: 1.5, theta: 0.0}
regions:
  - {name: Hex, kind: room, colour: blue, polygon: [[6, 6.5], [7, 6], [8, 6.5], [8, 7.5], [7, 8], [6, 7.5]]}
  - {name: Tri, kind: room, colour: green, polygon: [[9, 1], [11.5, 1], [11.5, 3.5]]}
  - {name: Rock, kind: obstacle, colour: gray, polygon: [[3, 2], [4.5, 1.2], [5.5, 2.5], [4.2, 4], [3.2, 3.4]]}
  - {name: WallA, kind: wall, colour: gray, box: [0, 4.6, 5, 5.2]}
  - {name: WallB, kind: wall, colour: gray, box: [5.0, 12, 5, 5.2]}
  - {name: Gate, kind: door, colour: red, polygon: [[4.6, 5], [5.0, 5], [5.0, 5.2], [4.6, 5.2]]}
  - {name: Badge, kind: key, colour: red, polygon: [[8, 2], [8.8, 2.4], [8.4, 3.2], [7.7, 2.9]]}
  - {name: Dock, kind: charger, colour: yellow, box: [0.3, 1.2, 3.5, 4.4]}
  - {name: Nook, kind: goal, colour: magenta, polygon: [[1, 7], [2.5, 6.5], [3, 8.5], [1.5, 9]]}
rules:
  - name: no_walls
    description: never touch a wall or the rock
    stl: always (not (in(WallA) or in(WallB) or in(Rock)))
  - name: gate_needs_badge
    description: cross the gate only after the badge
    stl: ((not in(Gate)) until in(Badge)) or always (not in(Gate))
