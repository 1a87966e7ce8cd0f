# A map invented for the dataset tests (none of the three built-in ones): polygon beds and a pond,
# a standing rule that keeps the robot off the pond, and a robot slower than the built-in ones.
name: greenhouse
title: Greenhouse
description: >-
  A 12 m x 8 m greenhouse: three planting beds drawn as polygons, a potting shed, a water tap and a pond
  the robot must never enter.
bounds: [0, 12, 0, 8]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 1.5
  w_max: 2.5
  start: {x: 1, y: 1, theta: 0.0}
regions:
  - {name: BedA,  kind: room,     colour: green,  polygon: [[2.5, 5], [5, 5], [5.5, 6.5], [4, 7.5], [2.5, 7]]}
  - {name: BedB,  kind: room,     colour: olive,  polygon: [[7, 5.5], [10.5, 5.2], [11, 7.5], [7.5, 7.6]]}
  - {name: Shed,  kind: room,     colour: brown,  box: [9.5, 11.5, 0.5, 2.5]}
  - {name: Tap,   kind: charger,  colour: cyan,   polygon: [[5.6, 0.4], [6.6, 0.4], [6.1, 1.4]]}
  - {name: Pond,  kind: obstacle, colour: blue,   polygon: [[5, 2.5], [7.5, 2.3], [8, 3.8], [6.2, 4.6], [4.8, 3.8]]}
rules:
  - name: keep_out_of_the_pond
    description: never enter the pond
    stl: always not in(Pond)
