# Chip's Challenge as used by AutoTAMP ("env1": Sun et al.'s door puzzle plus a second goal),
# geometry from ../shared/scenarios.md.
# A box is [x_min, x_max, y_min, y_max] in metres; in(Name) means x_min < x < x_max and y_min < y < y_max.
# Walls are centre-line segments thickened to 0.2 across their length (half-width 0.1). The four
# boundary walls are kept to the part inside the map (0.1 thick): the robot cannot reach the outer
# half without first crossing the inner one.
name: chip
title: Chip's Challenge
description: >-
  Rooms separated by walls; every doorway is closed by a door that the robot may cross only after it
  has visited the key with the same number. The robot must never touch a wall. The start room
  (x 2-6, y 0-4, with the corridor x 4-6, y 4-6) holds key1 and key2; door1 leads to the lower-left
  room (key3); door4 joins the lower-left room to the middle-left room (x 0-4, y 4-6, key5); door2
  leads from the corridor to the right room (goal2); door3 joins the right room to the lower-right
  room (key4); door5 joins the right room to the top strip (y 6-8, goal1).
bounds: [0, 8, 0, 8]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 3.0
  w_max: 5.0
  start: {x: 4.5, y: 2, theta: 0.0}
regions:
  - {name: wall1, kind: wall, colour: gray, box: [0, 8, 0, 0.1]}      # boundary y = 0
  - {name: wall2, kind: wall, colour: gray, box: [0, 8, 7.9, 8]}      # boundary y = 8
  - {name: wall3, kind: wall, colour: gray, box: [0, 0.1, 0, 8]}      # boundary x = 0
  - {name: wall4, kind: wall, colour: gray, box: [7.9, 8, 0, 8]}      # boundary x = 8
  - {name: wall5, kind: wall, colour: gray, box: [0, 7, 5.9, 6.1]}    # y = 6 for x in [0, 7]
  - {name: wall6, kind: wall, colour: gray, box: [1.9, 2.1, 1, 4]}    # x = 2 for y in [1, 4]
  - {name: wall7, kind: wall, colour: gray, box: [2, 4, 3.9, 4.1]}    # y = 4 for x in [2, 4]
  - {name: wall8, kind: wall, colour: gray, box: [3.9, 4.1, 4, 6]}    # x = 4 for y in [4, 6]
  - {name: wall9, kind: wall, colour: gray, box: [5.9, 6.1, 0, 5]}    # x = 6 for y in [0, 5]
  - {name: door1, kind: door, colour: red,    box: [1.9, 2.1, 0, 1]}
  - {name: door2, kind: door, colour: blue,   box: [5.9, 6.1, 5, 6]}
  - {name: door3, kind: door, colour: green,  box: [6, 8, 1.9, 2.1]}
  - {name: door4, kind: door, colour: yellow, box: [0, 2, 3.9, 4.1]}
  - {name: door5, kind: door, colour: orange, box: [7, 8, 5.9, 6.1]}
  - {name: key1, kind: key, colour: red,    box: [4.45, 5.55, 0.45, 1.55]}
  - {name: key2, kind: key, colour: blue,   box: [2.45, 3.55, 2.45, 3.55]}
  - {name: key3, kind: key, colour: green,  box: [0.45, 1.55, 0.45, 1.55]}
  - {name: key4, kind: key, colour: yellow, box: [6.45, 7.55, 0.45, 1.55]}
  - {name: key5, kind: key, colour: orange, box: [2.45, 3.55, 4.45, 5.55]}
  - {name: goal1, kind: goal, colour: magenta, box: [0.5, 1.5, 6.5, 7.5]}
  - {name: goal2, kind: goal, colour: magenta, box: [6.7, 7.5, 3.7, 4.5]}
rules:
  - name: no_wall_contact
    description: never touch a wall
    stl: always (not (in(wall1) or in(wall2) or in(wall3) or in(wall4) or in(wall5) or in(wall6) or in(wall7) or in(wall8) or in(wall9)))
  - name: door1_needs_key1
    description: cross door1 only after visiting key1
    stl: ((not in(door1)) until in(key1)) or always (not in(door1))
  - name: door2_needs_key2
    description: cross door2 only after visiting key2
    stl: ((not in(door2)) until in(key2)) or always (not in(door2))
  - name: door3_needs_key3
    description: cross door3 only after visiting key3
    stl: ((not in(door3)) until in(key3)) or always (not in(door3))
  - name: door4_needs_key4
    description: cross door4 only after visiting key4
    stl: ((not in(door4)) until in(key4)) or always (not in(door4))
  - name: door5_needs_key5
    description: cross door5 only after visiting key5
    stl: ((not in(door5)) until in(key5)) or always (not in(door5))
