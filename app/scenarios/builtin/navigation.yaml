# A battery-powered robot in a cluttered field, geometry from ../shared/scenarios.md.
# A box is [x_min, x_max, y_min, y_max] in metres; in(Name) means x_min < x < x_max and y_min < y < y_max.
name: navigation
title: Navigation with charging
description: >-
  A battery-powered robot in a cluttered 10 m x 10 m field. It must always avoid every obstacle and
  must first charge at a charging station, staying inside it for 3 s, before it pursues any goal. Any
  of the stations C1, C2 and C3 will do: no rule asks for the nearest one, so an instruction that wants
  a particular station must name it (for example always[0,3] in(C1)).
bounds: [0, 10, 0, 10]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 3.0
  w_max: 5.0
  start: {x: 1, y: 1, theta: 0.0}
regions:
  - {name: O1, kind: obstacle, colour: gray, box: [2, 3, 2, 5.5]}
  - {name: O2, kind: obstacle, colour: gray, box: [4, 6.5, 6, 7]}
  - {name: O3, kind: obstacle, colour: gray, box: [6, 7, 1, 4]}
  - {name: O4, kind: obstacle, colour: gray, box: [0.5, 2.5, 7, 8]}
  - {name: O5, kind: obstacle, colour: gray, box: [8, 9, 5, 7.5]}
  - {name: O6, kind: obstacle, colour: gray, box: [4, 5, 2.5, 4.5]}
  - {name: O7, kind: obstacle, colour: gray, box: [7.5, 10, 8.2, 8.6]}
  - {name: C1, kind: charger, colour: yellow, box: [0.3, 1.3, 4.3, 5.3]}
  - {name: C2, kind: charger, colour: yellow, box: [4.5, 5.5, 0.3, 1.3]}
  - {name: C3, kind: charger, colour: yellow, box: [7.5, 8.5, 3.0, 4.0]}
  - {name: G1, kind: goal, colour: green, box: [3, 4, 8.5, 9.5]}
  - {name: G2, kind: goal, colour: green, box: [8.7, 9.7, 9.0, 9.9]}
  - {name: G3, kind: goal, colour: green, box: [8.5, 9.5, 0.5, 1.5]}
  - {name: G4, kind: goal, colour: green, box: [5, 6, 4.8, 5.6]}
rules:
  - name: avoid_obstacles
    description: always avoid every obstacle
    stl: always (not (in(O1) or in(O2) or in(O3) or in(O4) or in(O5) or in(O6) or in(O7)))
  - name: charge_before_goals
    description: charge for 3 s at a charging station before pursuing any goal
    stl: (not (in(G1) or in(G2) or in(G3) or in(G4))) until (always[0,3] (in(C1) or in(C2) or in(C3)))
