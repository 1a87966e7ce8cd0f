# A held-out test map for the solver (tests/solver/test_maps.py): a warehouse floor with aisles of
# shelves, pick stations between them, a charger and a loading dock a robot may enter only once
# charged. Not tuned on: the solver was tuned on bench/data/solver_tuning_maps.
name: warehouse
title: Warehouse aisles
description: >-
  A 30 m x 20 m warehouse. Five rows of shelves run east-west (each split by a cross aisle at x 14-16),
  with 2 m aisles between them; pick stations stand in the aisles. A spill in the cross aisle must be
  avoided like the shelves. The loading dock may be entered only after charging for 2 s.
bounds: [0, 30, 0, 20]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 1.5
  w_max: 2.0
  start: {x: 2, y: 2, theta: 0.0}
regions:
  - {name: ShelfA1, kind: obstacle, colour: brown, box: [4, 14, 3, 4]}
  - {name: ShelfA2, kind: obstacle, colour: brown, box: [16, 26, 3, 4]}
  - {name: ShelfB1, kind: obstacle, colour: brown, box: [4, 14, 6, 7]}
  - {name: ShelfB2, kind: obstacle, colour: brown, box: [16, 26, 6, 7]}
  - {name: ShelfC1, kind: obstacle, colour: brown, box: [4, 14, 9, 10]}
  - {name: ShelfC2, kind: obstacle, colour: brown, box: [16, 26, 9, 10]}
  - {name: ShelfD1, kind: obstacle, colour: brown, box: [4, 14, 12, 13]}
  - {name: ShelfD2, kind: obstacle, colour: brown, box: [16, 26, 12, 13]}
  - {name: ShelfE1, kind: obstacle, colour: brown, box: [4, 14, 15, 16]}
  - {name: ShelfE2, kind: obstacle, colour: brown, box: [16, 26, 15, 16]}
  - {name: Spill, kind: obstacle, colour: black, polygon: [[14.6, 7.6], [15.5, 7.9], [15.2, 8.6], [14.7, 8.4]]}
  - {name: PickA, kind: goal, colour: green, box: [6, 8, 4.3, 5.7]}
  - {name: PickB, kind: goal, colour: green, box: [20, 22, 10.3, 11.7]}
  - {name: PickC, kind: goal, colour: green, box: [10, 12, 13.3, 14.7]}
  - {name: PickD, kind: goal, colour: green, polygon: [[23.5, 7.3], [25.5, 7.3], [26, 8], [25.5, 8.7], [23.5, 8.7]]}
  - {name: Charge, kind: charger, colour: yellow, box: [1, 2.5, 17, 18.5]}
  - {name: Dock, kind: room, colour: blue, box: [27, 29.5, 0.5, 4]}
  - {name: Office, kind: room, colour: cyan, polygon: [[0.5, 8], [3, 8.5], [3, 12.5], [0.5, 13.5]]}
rules:
  - name: avoid_shelves
    description: never touch a shelf or the spill
    stl: always (not (in(ShelfA1) or in(ShelfA2) or in(ShelfB1) or in(ShelfB2) or in(ShelfC1) or in(ShelfC2) or in(ShelfD1) or in(ShelfD2) or in(ShelfE1) or in(ShelfE2) or in(Spill)))
  - name: charge_before_dock
    description: charge for 2 s before entering the loading dock
    stl: ((not in(Dock)) until (always[0,2] in(Charge))) or always (not in(Dock))
