# A map for the replay page's tests (tests/viewer/test_maps.py), unlike the built-ins: a 120 m x 80 m
# campus with polygonal buildings, a polygonal lake, a diagonal wall drawn as a polygon and 18 small
# trees (boxes, placed once by a seeded script and written out).
name: campus
title: Campus grounds
description: >-
  A 120 m x 80 m campus. The library (a pentagon, north-west) and the lab (an L, south-east) are rooms;
  the lake (south-west of the middle) and the trees are obstacles; a diagonal wall runs north-east of the
  middle. The fountain (a triangle, north) is a goal, the dock (west edge) a charger.
bounds: [0, 120, 0, 80]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 2.0
  w_max: 3.0
  start: {x: 8, y: 8, theta: 0.0}
regions:
  - {name: Library, kind: room, colour: blue, polygon: [[20, 50], [45, 45], [55, 60], [40, 72], [22, 68]]}
  - {name: Lab, kind: room, colour: red, polygon: [[70, 10], [110, 10], [110, 25], [90, 25], [90, 40], [70, 40]]}
  - {name: Lake, kind: obstacle, colour: cyan, polygon: [[30, 15], [45, 12], [52, 22], [44, 32], [30, 28]]}
  - {name: Ridge, kind: wall, colour: gray, polygon: [[60, 45], [100, 65], [99, 67.5], [59, 47.5]]}
  - {name: Fountain, kind: goal, colour: magenta, polygon: [[60, 70], [68, 70], [64, 77]]}
  - {name: Dock, kind: charger, colour: yellow, box: [1, 7, 68, 76]}
  - {name: Tree1, kind: obstacle, colour: green, box: [63.3, 64.5, 30, 31.2]}
  - {name: Tree2, kind: obstacle, colour: green, box: [18, 19.2, 20, 21.2]}
  - {name: Tree3, kind: obstacle, colour: green, box: [21.1, 22.3, 38.6, 39.8]}
  - {name: Tree4, kind: obstacle, colour: green, box: [75.6, 76.8, 73.9, 75.1]}
  - {name: Tree5, kind: obstacle, colour: green, box: [18.6, 19.8, 21.7, 22.9]}
  - {name: Tree6, kind: obstacle, colour: green, box: [23.8, 25, 20.6, 21.8]}
  - {name: Tree7, kind: obstacle, colour: green, box: [30.1, 31.3, 38.3, 39.5]}
  - {name: Tree8, kind: obstacle, colour: green, box: [109.2, 110.4, 52.7, 53.9]}
  - {name: Tree9, kind: obstacle, colour: green, box: [15.6, 16.8, 29.9, 31.1]}
  - {name: Tree10, kind: obstacle, colour: green, box: [97.8, 99, 73.9, 75.1]}
  - {name: Tree11, kind: obstacle, colour: green, box: [55.7, 56.9, 38.3, 39.5]}
  - {name: Tree12, kind: obstacle, colour: green, box: [62.5, 63.7, 72.9, 74.1]}
  - {name: Tree13, kind: obstacle, colour: green, box: [93.7, 94.9, 73.3, 74.5]}
  - {name: Tree14, kind: obstacle, colour: green, box: [107.5, 108.7, 73.6, 74.8]}
  - {name: Tree15, kind: obstacle, colour: green, box: [104.5, 105.7, 59.2, 60.4]}
  - {name: Tree16, kind: obstacle, colour: green, box: [112.2, 113.4, 50.4, 51.6]}
  - {name: Tree17, kind: obstacle, colour: green, box: [111.2, 112.4, 49.9, 51.1]}
  - {name: Tree18, kind: obstacle, colour: green, box: [43.3, 44.5, 36.5, 37.7]}
rules:
  - name: no_collision
    description: never touch the lake or the ridge
    stl: always (not (in(Lake) or in(Ridge)))
