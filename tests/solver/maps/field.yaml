# A held-out test map for the solver (tests/solver/test_maps.py): an open field with many small rocks
# (boxes and polygons), a pond, flags to visit and a base station. Rocks placed once by a seeded
# script and written out. Not tuned on: the solver was tuned on bench/data/solver_tuning_maps.
name: field
title: Rocky field
description: >-
  A 20 m x 20 m field scattered with small rocks and a pond, all to be avoided. Flags stand around
  the field, a tower in the north, a meadow in the middle and a base station on the west edge.
bounds: [0, 20, 0, 20]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 3.0
  w_max: 5.0
  start: {x: 1.5, y: 1.5, theta: 0.0}
regions:
  - {name: Pond, kind: obstacle, colour: blue, polygon: [[5, 5], [7.5, 4.5], [8.5, 6.5], [7, 8], [5.2, 7.4]]}
  - {name: Rock1, kind: obstacle, colour: gray, polygon: [[0.71, 4.69], [0.73, 5.14], [0.33, 4.93]]}
  - {name: Rock2, kind: obstacle, colour: gray, polygon: [[1.14, 7.26], [0.72, 7.56], [0.31, 7.26], [0.47, 6.77], [0.98, 6.77]]}
  - {name: Rock3, kind: obstacle, colour: gray, polygon: [[0.81, 13.02], [1.32, 12.96], [1.12, 13.43]]}
  - {name: Rock4, kind: obstacle, colour: gray, box: [2.35, 3.14, 6.28, 6.99]}
  - {name: Rock5, kind: obstacle, colour: gray, polygon: [[2.96, 10.89], [3.13, 11.23], [2.76, 11.21]]}
  - {name: Rock6, kind: obstacle, colour: gray, polygon: [[3.08, 12.18], [3.34, 12.44], [3.25, 12.79], [2.9, 12.9], [2.64, 12.64], [2.72, 12.28]]}
  - {name: Rock7, kind: obstacle, colour: gray, box: [2.45, 3.25, 16.6, 17.26]}
  - {name: Rock8, kind: obstacle, colour: gray, box: [2.81, 3.58, 18.18, 18.93]}
  - {name: Rock9, kind: obstacle, colour: gray, box: [5.09, 5.79, 8.5, 9.11]}
  - {name: Rock10, kind: obstacle, colour: gray, box: [4.81, 5.67, 10.47, 11.2]}
  - {name: Rock11, kind: obstacle, colour: gray, box: [4.22, 4.95, 18.29, 19.05]}
  - {name: Rock12, kind: obstacle, colour: gray, polygon: [[7.1, 0.55], [6.97, 0.92], [6.58, 0.91], [6.47, 0.54], [6.79, 0.31]]}
  - {name: Rock13, kind: obstacle, colour: gray, polygon: [[7.06, 11.53], [7.06, 11.04], [7.52, 10.88], [7.82, 11.27], [7.53, 11.68]]}
  - {name: Rock14, kind: obstacle, colour: gray, polygon: [[7.71, 18.94], [7.37, 19.14], [7.37, 18.74]]}
  - {name: Rock15, kind: obstacle, colour: gray, polygon: [[8.45, 1.01], [8.4, 0.81], [8.55, 0.66], [8.75, 0.72], [8.8, 0.92], [8.65, 1.06]]}
  - {name: Rock16, kind: obstacle, colour: gray, polygon: [[11.34, 3.22], [11.09, 2.94], [11.2, 2.59], [11.56, 2.51], [11.82, 2.78], [11.7, 3.14]]}
  - {name: Rock17, kind: obstacle, colour: gray, box: [12.34, 13.14, 0.5, 1.26]}
  - {name: Rock18, kind: obstacle, colour: gray, box: [12.47, 12.97, 12.48, 12.97]}
  - {name: Rock19, kind: obstacle, colour: gray, polygon: [[15.4, 10.91], [15.74, 11.33], [15.2, 11.42]]}
  - {name: Rock20, kind: obstacle, colour: gray, polygon: [[14.3, 12.38], [15.03, 12.51], [14.55, 13.07]]}
  - {name: Rock21, kind: obstacle, colour: gray, polygon: [[16.65, 0.46], [17.3, 0.21], [17.19, 0.9]]}
  - {name: Rock22, kind: obstacle, colour: gray, polygon: [[16.5, 10.72], [16.74, 10.53], [17.0, 10.7], [16.91, 11.0], [16.61, 11.01]]}
  - {name: Rock23, kind: obstacle, colour: gray, polygon: [[19.07, 4.84], [18.74, 4.71], [19.01, 4.5]]}
  - {name: Rock24, kind: obstacle, colour: gray, box: [18.23, 18.89, 8.85, 9.54]}
  - {name: Rock25, kind: obstacle, colour: gray, box: [18.47, 18.92, 12.32, 12.68]}
  - {name: Rock26, kind: obstacle, colour: gray, box: [18.47, 19.18, 17.12, 17.74]}
  - {name: Flag1, kind: goal, colour: red, polygon: [[16, 16], [17.5, 16.4], [17, 17.8], [15.8, 17.2]]}
  - {name: Flag2, kind: goal, colour: red, box: [3, 4.2, 14.5, 15.7]}
  - {name: Flag3, kind: goal, colour: red, polygon: [[15.5, 3], [17, 3], [16.25, 4.4]]}
  - {name: Flag4, kind: goal, colour: red, box: [9.2, 10.4, 9.4, 10.6]}
  - {name: Base, kind: charger, colour: yellow, box: [0.4, 1.6, 9, 10.2]}
  - {name: Tower, kind: goal, colour: blue, polygon: [[9.5, 17.5], [11, 17.2], [11.5, 18.6], [10, 19.2], [9.2, 18.6]]}
  - {name: Meadow, kind: room, colour: green, polygon: [[12, 6.5], [15, 6], [16, 8.5], [13.5, 10], [11.5, 9]]}
rules:
  - name: avoid_obstacles
    description: never touch a rock or the pond
    stl: always (not (in(Pond) or in(Rock1) or in(Rock2) or in(Rock3) or in(Rock4) or in(Rock5) or in(Rock6) or in(Rock7) or in(Rock8) or in(Rock9) or in(Rock10) or in(Rock11) or in(Rock12) or in(Rock13) or in(Rock14) or in(Rock15) or in(Rock16) or in(Rock17) or in(Rock18) or in(Rock19) or in(Rock20) or in(Rock21) or in(Rock22) or in(Rock23) or in(Rock24) or in(Rock25) or in(Rock26)))
