# A map for the replay page's tests (tests/viewer/test_maps.py): a 2 m x 1.5 m table top, far smaller
# than the built-ins, with a polygonal work zone, a cup to avoid (a polygon) and a tray to reach.
name: tabletop
title: Table top
description: >-
  A 2 m x 1.5 m table. The work zone is a quadrilateral in the middle, the cup (an octagon) stands in
  it, the tray (a triangle) is at the far right.
bounds: [0, 2, 0, 1.5]
robot:
  kind: unicycle
  dt: 0.05
  v_max: 0.3
  w_max: 2.0
  start: {x: 0.15, y: 0.15, theta: 0.0}
regions:
  - {name: Zone, kind: room, colour: green, polygon: [[0.4, 0.3], [1.4, 0.2], [1.5, 1.2], [0.5, 1.3]]}
  - {name: Cup, kind: obstacle, colour: brown, polygon: [[0.9, 0.6], [1.0, 0.56], [1.1, 0.6], [1.14, 0.7], [1.1, 0.8], [1.0, 0.84], [0.9, 0.8], [0.86, 0.7]]}
  - {name: Tray, kind: goal, colour: magenta, polygon: [[1.7, 0.5], [1.95, 0.75], [1.7, 1.0]]}
rules:
  - name: no_cup
    description: never touch the cup
    stl: always (not in(Cup))
