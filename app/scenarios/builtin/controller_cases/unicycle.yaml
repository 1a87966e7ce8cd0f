# Motional-verification cases for the unicycle (dt 0.1 s, v_max 3 m/s, w_max 5 rad/s).
# Each case: a start pose [x, y, theta], timed waypoints [x, y, t] (after the start), a duration (s)
# and an STL spec over x and y (or in(Name) of `scenario`); a controller passes a case when the
# trajectory OUR simulator drives with its controls has robustness >= 0. `covers` tags what the case
# exercises. Most specs end with a hold clause: stay at the last waypoint after its time.
robot: {kind: unicycle, dt: 0.1, v_max: 3.0, w_max: 5.0}
cases:
  - name: long_leg_full_speed
    covers: [long_leg]
    description: "9 m straight at 3 m/s with 0.2 s to spare, inside a 0.6 m wide lane"
    start: [0.5, 5, 0]
    waypoints: [[9.5, 5, 3.2]]
    duration: 4.2
    spec: >-
      eventually[0, 3.2] (x > 9.25 and x < 9.75 and y > 4.75 and y < 5.25) and always[0, 3.2] (y > 4.7 and y < 5.3) and always[3.5, 4.2] (x > 9.25 and x < 9.75 and y > 4.75 and y < 5.25)
  - name: long_diagonal_full_speed
    covers: [long_leg]
    description: "a 9.9 m diagonal leg at full speed"
    start: [1, 1, 0.7854]
    waypoints: [[8, 8, 3.5]]
    duration: 4.5
    spec: >-
      eventually[0, 3.5] (x > 7.75 and x < 8.25 and y > 7.75 and y < 8.25) and always[3.8, 4.5] (x > 7.75 and x < 8.25 and y > 7.75 and y < 8.25)
  - name: facing_away_start
    covers: [facing_away]
    description: "starts facing the opposite way: turn in place, then 3 m"
    start: [5, 5, 3.1416]
    waypoints: [[8, 5, 1.9]]
    duration: 2.9
    spec: >-
      eventually[0, 1.9] (x > 7.75 and x < 8.25 and y > 4.75 and y < 5.25) and always[2.2, 2.9] (x > 7.75 and x < 8.25 and y > 4.75 and y < 5.25)
  - name: facing_away_diagonal
    covers: [facing_away, tight_deadline]
    description: "starts facing 135 degrees away from its goal"
    start: [5, 5, -0.7854]
    waypoints: [[3, 7, 1.7]]
    duration: 2.7
    spec: >-
      eventually[0, 1.7] (x > 2.75 and x < 3.25 and y > 6.75 and y < 7.25) and always[2, 2.7] (x > 2.75 and x < 3.25 and y > 6.75 and y < 7.25)
  - name: right_angle_turn
    covers: [sharp_turn]
    description: "3 m, a 90 degree left turn, 3 m"
    start: [1, 1, 0]
    waypoints: [[4, 1, 1.5], [4, 4, 3]]
    duration: 4
    spec: >-
      eventually[0, 1.5] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and eventually[1.5, 3.0] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25) and always[3.3, 4] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25)
  - name: acute_turn
    covers: [sharp_turn]
    description: "a 146 degree turn back to the upper left"
    start: [1, 5, 0]
    waypoints: [[5, 5, 1.7], [2, 7, 3.4]]
    duration: 4.4
    spec: >-
      eventually[0, 1.7] (x > 4.75 and x < 5.25 and y > 4.75 and y < 5.25) and eventually[1.7, 3.4] (x > 1.75 and x < 2.25 and y > 6.75 and y < 7.25) and always[3.7, 4.4] (x > 1.75 and x < 2.25 and y > 6.75 and y < 7.25)
  - name: zigzag
    covers: [sharp_turn]
    description: "four legs with alternating 90 degree turns"
    start: [1, 1, 0]
    waypoints: [[3, 3, 1.5], [5, 1, 3], [7, 3, 4.5], [9, 1, 6]]
    duration: 7
    spec: >-
      eventually[0, 1.5] (x > 2.75 and x < 3.25 and y > 2.75 and y < 3.25) and eventually[1.5, 3.0] (x > 4.75 and x < 5.25 and y > 0.75 and y < 1.25) and eventually[3.0, 4.5] (x > 6.75 and x < 7.25 and y > 2.75 and y < 3.25) and eventually[4.5, 6.0] (x > 8.75 and x < 9.25 and y > 0.75 and y < 1.25) and always[6.3, 7] (x > 8.75 and x < 9.25 and y > 0.75 and y < 1.25)
  - name: reversal
    covers: [reversal]
    description: "4 m out and straight back along the same line"
    start: [1, 5, 0]
    waypoints: [[5, 5, 1.8], [1, 5, 3.8]]
    duration: 4.8
    spec: >-
      eventually[0, 1.8] (x > 4.75 and x < 5.25 and y > 4.75 and y < 5.25) and eventually[1.8, 3.8] (x > 0.75 and x < 1.25 and y > 4.75 and y < 5.25) and always (y > 4.7 and y < 5.3) and always[4.1, 4.8] (x > 0.75 and x < 1.25 and y > 4.75 and y < 5.25)
  - name: reversal_shuttle
    covers: [reversal, tight_deadline]
    description: "three 2 m shuttles, each after a 180 degree turn, with little time to spare"
    start: [2, 2, 0]
    waypoints: [[4, 2, 1.2], [2, 2, 2.3], [4, 2, 3.4]]
    duration: 4.4
    spec: >-
      eventually[0, 1.2] (x > 3.75 and x < 4.25 and y > 1.75 and y < 2.25) and eventually[1.2, 2.3] (x > 1.75 and x < 2.25 and y > 1.75 and y < 2.25) and eventually[2.3, 3.4] (x > 3.75 and x < 4.25 and y > 1.75 and y < 2.25) and always[3.7, 4.4] (x > 3.75 and x < 4.25 and y > 1.75 and y < 2.25)
  - name: dwell_at_point
    covers: [dwell]
    description: "reach a point, stay there 2.5 s, then go on"
    start: [1, 1, 0]
    waypoints: [[4, 1, 1.5], [4, 1, 4], [4, 4, 5.5]]
    duration: 6.5
    spec: >-
      eventually[0, 1.5] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and always[1.5, 4.0] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and eventually[4.0, 5.5] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25) and always[5.8, 6.5] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25)
  - name: wait_at_start
    covers: [dwell]
    description: "stay at the start for 2 s before leaving"
    start: [1, 1, 0]
    waypoints: [[1, 1, 2], [4, 1, 3.5]]
    duration: 4.5
    spec: >-
      always[0, 2.0] (x > 0.75 and x < 1.25 and y > 0.75 and y < 1.25) and eventually[2.0, 3.5] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and always[3.8, 4.5] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25)
  - name: tight_deadline_straight
    covers: [tight_deadline, long_leg]
    description: "3.3 m in 1.2 s (1.1 s at full speed)"
    start: [1, 1, 0]
    waypoints: [[4.3, 1, 1.2]]
    duration: 2.2
    spec: >-
      eventually[0, 1.2] (x > 4.05 and x < 4.55 and y > 0.75 and y < 1.25) and always[1.5, 2.2] (x > 4.05 and x < 4.55 and y > 0.75 and y < 1.25)
  - name: tight_deadline_after_turn
    covers: [tight_deadline, sharp_turn]
    description: "a 90 degree turn between two 3 m legs, 0.1 s to spare"
    start: [1, 1, 0]
    waypoints: [[4, 1, 1.2], [4, 4, 2.3]]
    duration: 3.3
    spec: >-
      eventually[0, 1.2] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and eventually[1.2, 2.3] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25) and always[2.6, 3.3] (x > 3.75 and x < 4.25 and y > 3.75 and y < 4.25)
  - name: obstacle_corridor
    covers: [obstacle, long_leg]
    description: "8 m through a 0.6 m gap between two obstacles"
    start: [1, 5, 0]
    waypoints: [[9, 5, 3.2]]
    duration: 4.2
    spec: >-
      always not (x > 3 and x < 5 and y > 5.3 and y < 6) and always not (x > 5 and x < 7 and y > 4 and y < 4.7) and eventually[0, 3.2] (x > 8.75 and x < 9.25 and y > 4.75 and y < 5.25) and always[3.5, 4.2] (x > 8.75 and x < 9.25 and y > 4.75 and y < 5.25)
  - name: obstacle_inside_corner
    covers: [obstacle, sharp_turn]
    description: "a 90 degree turn around an obstacle 0.3 m inside the corner"
    start: [1, 1, 0]
    waypoints: [[5, 1, 1.7], [5, 5, 3.4]]
    duration: 4.4
    spec: >-
      always not (x > 1.5 and x < 4.7 and y > 1.3 and y < 4.5) and eventually[0, 1.7] (x > 4.75 and x < 5.25 and y > 0.75 and y < 1.25) and eventually[1.7, 3.4] (x > 4.75 and x < 5.25 and y > 4.75 and y < 5.25) and always[3.7, 4.4] (x > 4.75 and x < 5.25 and y > 4.75 and y < 5.25)
  - name: navigation_charge_then_goal
    covers: [obstacle, dwell]
    description: "charge 3 s in C2, then thread between O6 and O3 to G4"
    scenario: navigation
    start: [1, 1, 0]
    waypoints: [[5, 0.8, 1.6], [5, 0.8, 5], [5.5, 2, 5.8], [5.5, 5.2, 7]]
    duration: 8
    spec: >-
      always (not in(O1) and not in(O3) and not in(O6)) and always[1.8, 4.8] in(C2) and eventually[6, 7.2] in(G4) and always[7.3, 8] (x > 5.25 and x < 5.75 and y > 4.95 and y < 5.45)
  - name: household_rooms
    covers: [sharp_turn, dwell]
    description: "1 s in the LivingRoom, then a sharp turn back to the Kitchen"
    scenario: household
    start: [1, 3, 1]
    waypoints: [[3.5, 4.5, 1.5], [3.5, 4.5, 2.5], [0.5, 1, 4.5]]
    duration: 5.5
    spec: >-
      eventually[0, 1.5] always[0, 1] in(LivingRoom) and eventually[3, 4.7] in(Kitchen) and always not in(DiningRoom) and always[4.8, 5.5] (x > 0.25 and x < 0.75 and y > 0.75 and y < 1.25)
  - name: chip_through_door
    covers: [obstacle, sharp_turn]
    description: "key1, then through the 1 m doorway door1 between walls to key3"
    scenario: chip
    start: [4.5, 2, 0]
    waypoints: [[5, 1, 1], [2.6, 0.5, 2.4], [1.4, 0.5, 3], [1, 1, 3.6]]
    duration: 4.6
    spec: >-
      always not (in(wall1) or in(wall6) or in(wall9)) and eventually[0, 1.2] in(key1) and eventually[1, 3] in(door1) and eventually[3, 3.8] in(key3) and always[3.9, 4.6] (x > 0.75 and x < 1.25 and y > 0.75 and y < 1.25)
  - name: corner_120_at_speed
    covers: [sharp_turn, tight_deadline]
    description: "3 m at full speed, 60 degrees left onto a 0.8 m leg, reaching its end at an angle, then a 120 degree corner onto a 2.4 m leg with 0.1 s to spare"
    start: [1, 1, 0]
    waypoints: [[4, 1, 1.1], [4.4, 1.7, 1.7], [2, 1.7, 3]]
    duration: 4
    spec: >-
      eventually[0, 1.1] (x > 3.75 and x < 4.25 and y > 0.75 and y < 1.25) and eventually[1.1, 1.7] (x > 4.15 and x < 4.65 and y > 1.45 and y < 1.95) and eventually[1.7, 3.0] (x > 1.75 and x < 2.25 and y > 1.45 and y < 1.95) and always[3.3, 4] (x > 1.75 and x < 2.25 and y > 1.45 and y < 1.95)
  - name: chip_door_corner
    covers: [obstacle, sharp_turn, tight_deadline]
    description: "reach the point before door1 at an angle from 0.5 m, turn onto the door line through the 0.9 m gap between wall1 and wall6, then sharply north along wall6"
    scenario: chip
    start: [3, 1, -0.2618]
    waypoints: [[2.8, 0.5, 0.7], [1.4, 0.5, 1.2], [1.5, 3, 2.6]]
    duration: 3.6
    spec: >-
      always not (in(wall1) or in(wall3) or in(wall6) or in(wall7)) and eventually[0, 0.7] (x > 2.55 and x < 3.05 and y > 0.25 and y < 0.75) and eventually[0.7, 1.2] (x > 1.15 and x < 1.65 and y > 0.25 and y < 0.75) and eventually[0.5, 1.2] in(door1) and eventually[1.2, 2.6] (x > 1.25 and x < 1.75 and y > 2.75 and y < 3.25) and always[2.9, 3.6] (x > 1.25 and x < 1.75 and y > 2.75 and y < 3.25)
