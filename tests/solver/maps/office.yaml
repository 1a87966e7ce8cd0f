# A held-out test map for the solver (tests/solver/test_maps.py): an office floor with polygonal rooms
# behind walls with narrow doorways, a table to avoid and a server room that needs a badge.
# Not tuned on: the solver was tuned on bench/data/solver_tuning_maps.
name: office
title: Office floor
description: >-
  A 16 m x 12 m office. A corridor (y 4-8) runs between two walls; the lower wall has a 0.5 m doorway
  into the lab (west) and a 0.35 m one into the kitchen (east), which are also joined by a 0.45 m
  doorway in the wall at x = 8. The upper wall has a doorway into the meeting room and one into the
  server room, which may be crossed only after picking up the badge. Never touch a wall or the table.
bounds: [0, 16, 0, 12]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 2.0
  w_max: 4.0
  start: {x: 1.5, y: 6, theta: 0.0}
regions:
  - {name: WallS1, kind: wall, colour: gray, box: [0, 3, 3.9, 4.1]}
  - {name: WallS2, kind: wall, colour: gray, box: [3.5, 11, 3.9, 4.1]}
  - {name: WallS3, kind: wall, colour: gray, box: [11.35, 16, 3.9, 4.1]}
  - {name: WallMid, kind: wall, colour: gray, box: [7.9, 8.1, 0, 1.5]}
  - {name: WallMid2, kind: wall, colour: gray, box: [7.9, 8.1, 1.95, 3.9]}
  - {name: WallN1, kind: wall, colour: gray, box: [0, 5, 7.9, 8.1]}
  - {name: WallN2, kind: wall, colour: gray, box: [5.6, 13, 7.9, 8.1]}
  - {name: WallN3, kind: wall, colour: gray, box: [13.5, 16, 7.9, 8.1]}
  - {name: WallSrv, kind: wall, colour: gray, box: [10.9, 11.1, 8.1, 12]}
  - {name: LabDoor, kind: door, colour: white, box: [3, 3.5, 3.9, 4.1]}
  - {name: KitchenDoor, kind: door, colour: white, box: [11, 11.35, 3.9, 4.1]}
  - {name: MeetDoor, kind: door, colour: white, box: [5, 5.6, 7.9, 8.1]}
  - {name: ServerDoor, kind: door, colour: red, box: [13, 13.5, 7.9, 8.1]}
  - {name: Lab, kind: room, colour: blue, polygon: [[0.3, 0.3], [6.5, 0.3], [7.6, 2], [6.5, 3.6], [0.3, 3.6]]}
  - {name: Kitchen, kind: room, colour: orange, polygon: [[8.6, 0.5], [15, 0.5], [15.5, 2], [15, 3.5], [9, 3.5]]}
  - {name: Meeting, kind: room, colour: green, polygon: [[0.4, 8.5], [10.5, 8.5], [10.5, 11.5], [2, 11.6]]}
  - {name: Table, kind: obstacle, colour: brown, polygon: [[4, 9.5], [7, 9.3], [7.3, 10.4], [4.3, 10.6]]}
  - {name: Server, kind: goal, colour: magenta, polygon: [[12.5, 10], [14.5, 9.6], [15.3, 11], [13, 11.5]]}
  - {name: Badge, kind: key, colour: red, polygon: [[9.5, 5.2], [10.3, 5.5], [10, 6.2], [9.3, 5.9]]}
  - {name: Printer, kind: goal, colour: cyan, box: [14.5, 15.5, 5.5, 6.5]}
  - {name: Coffee, kind: goal, colour: yellow, polygon: [[13, 1.2], [14, 1.2], [14.3, 2], [13.5, 2.6], [12.8, 2]]}
rules:
  - name: no_wall_contact
    description: never touch a wall or the table
    stl: always (not (in(WallS1) or in(WallS2) or in(WallS3) or in(WallMid) or in(WallMid2) or in(WallN1) or in(WallN2) or in(WallN3) or in(WallSrv) or in(Table)))
  - name: server_needs_badge
    description: cross the server room door only after visiting the badge
    stl: ((not in(ServerDoor)) until in(Badge)) or always (not in(ServerDoor))
