# Tuning map for the solver (not a held-out map): a yard with clusters of crates, a polygonal shed
# behind a narrow gap, a charger rule and slower robot limits.
name: yard
title: Yard (solver tuning)
bounds: [0, 14, 0, 14]
robot:
  kind: unicycle
  dt: 0.1
  v_max: 1.2
  w_max: 1.8
  start: {x: 1, y: 1, theta: 1.57}
regions:
  - {name: Crate1, kind: obstacle, colour: brown, box: [3, 4, 3, 4]}
  - {name: Crate2, kind: obstacle, colour: brown, box: [4.1, 5, 3, 4.5]}
  - {name: Crate3, kind: obstacle, colour: brown, polygon: [[6, 6], [7, 5.5], [7.5, 6.8], [6.4, 7.2]]}
  - {name: Crate4, kind: obstacle, colour: brown, polygon: [[9, 2], [10.5, 2.5], [9.5, 3.5]]}
  - {name: FenceW, kind: wall, colour: gray, box: [0, 6, 9, 9.2]}
  - {name: FenceE, kind: wall, colour: gray, box: [6.3, 14, 9, 9.2]}
  - {name: Shed, kind: room, colour: blue, polygon: [[8, 10], [12, 10], [13, 12], [10, 13.5], [7.5, 12]]}
  - {name: Pad, kind: charger, colour: yellow, polygon: [[11, 5], [12.5, 5.2], [12.2, 6.5], [11, 6.3]]}
  - {name: Bin, kind: goal, colour: green, box: [1, 2, 6, 7]}
  - {name: Post, kind: goal, colour: green, polygon: [[5, 1], [6, 0.6], [6.5, 1.6], [5.4, 2]]}
  - {name: Garden, kind: room, colour: green, polygon: [[1, 10.5], [4, 10], [5, 13], [1.5, 13.2]]}
rules:
  - name: avoid
    description: never touch crates or fences
    stl: always (not (in(Crate1) or in(Crate2) or in(Crate3) or in(Crate4) or in(FenceW) or in(FenceE)))
  - name: charge_before_shed
    description: charge for 2 s before entering the shed
    stl: ((not in(Shed)) until (always[0,2] in(Pad))) or always (not in(Shed))
