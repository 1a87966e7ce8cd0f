# Tuning map for the solver (not a held-out map): diagonal polygon walls, a 0.2 m slit, a polygon door
# (0.2 m) whose key needs a 2 s dwell, and a fast robot.
name: maze
title: Maze (solver tuning)
bounds: [0, 16, 0, 16]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 4.0
  w_max: 6.0
  start: {x: 1, y: 1, theta: 0.0}
regions:
  - {name: Diag1, kind: wall, colour: gray, polygon: [[0, 6], [7, 3], [7.3, 3.6], [0, 6.7]]}
  - {name: Diag2, kind: wall, colour: gray, polygon: [[7.5, 3.2], [16, 0], [16, 0.7], [7.8, 3.8]]}
  - {name: Bar, kind: wall, colour: gray, box: [4, 16, 9, 9.3]}
  - {name: Bar2, kind: wall, colour: gray, box: [0, 3.8, 9, 9.3]}
  - {name: Slit, kind: door, colour: red, polygon: [[3.8, 9], [4, 9], [4, 9.3], [3.8, 9.3]]}
  - {name: Pillar, kind: obstacle, colour: gray, polygon: [[8, 11], [9, 10.5], [10, 11.5], [9, 12.5], [8, 12]]}
  - {name: Tag, kind: key, colour: red, polygon: [[12, 5], [13, 5], [13.5, 6], [12.5, 6.8], [11.8, 6]]}
  - {name: Vault, kind: goal, colour: magenta, polygon: [[11, 13], [14, 13], [15, 15], [12, 15.5]]}
  - {name: Well, kind: goal, colour: blue, box: [1, 2, 12, 13]}
  - {name: Corner, kind: goal, colour: green, polygon: [[13, 1.5], [15.5, 1.2], [15.5, 3]]}
rules:
  - name: walls
    description: never touch a wall or the pillar
    stl: always (not (in(Diag1) or in(Diag2) or in(Bar) or in(Bar2) or in(Pillar)))
  - name: slit_after_tag
    description: cross the slit only after 2 s at the tag
    stl: ((not in(Slit)) until (always[0,2] in(Tag))) or always (not in(Slit))
