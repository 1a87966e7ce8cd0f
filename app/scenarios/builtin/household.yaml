# The T3 authors' household map (a redesign of the LTLMoP house), geometry from ../shared/scenarios.md.
# No walls: rooms are areas to enter or avoid; the floor between rooms is open.
# A box is [x_min, x_max, y_min, y_max] in metres; in(Name) means x_min < x < x_max and y_min < y < y_max.
name: household
title: Household
description: >-
  An open-plan house of eight rooms drawn as areas on a 10 m x 10 m floor. There are no walls:
  the robot may cross any room, so "avoid" a room means never entering its area.
bounds: [0, 10, 0, 10]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 3.0   # the authors' time planner assumes 3 m/s
  w_max: 5.0
  start: {x: 1, y: 3, theta: 1.0}
regions:
  - {name: RestRoom,      kind: room, colour: yellow,   box: [0, 3, 7.5, 10]}
  - {name: MasterBedroom, kind: room, colour: green,    box: [7, 10, 5.5, 10]}
  - {name: RestRoom2,     kind: room, colour: pink,     box: [7, 10, 2, 4]}
  - {name: ExerciseRoom,  kind: room, colour: deepblue, box: [4, 6, 8, 10]}
  - {name: LivingRoom,    kind: room, colour: blue,     box: [2, 5, 3, 6]}
  - {name: Kitchen,       kind: room, colour: cyan,     box: [0, 1, 0, 2]}
  - {name: DiningRoom,    kind: room, colour: purple,   box: [2, 4, 0, 1]}
  - {name: Bedroom,       kind: room, colour: red,      box: [5, 10, 0, 2]}
rules: []
