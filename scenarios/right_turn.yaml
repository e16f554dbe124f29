# A 90° right turn in a hall, the mirror of l_turn.yaml: the path runs 7.5 m along x, turns right
# and runs 5.5 m along -y. The AGV slows down, turns on the spot at the corner and follows the
# second leg.
name: right_turn
description: >
  Path with a 90° right corner in an 8 m wide hall; landmark groups every 2 m along the path.
seed: 5
duration_s: 45.0
mode: automatic
corridor:
  length_m: 12.0
  width_m: 8.0
  ceiling_height_m: 2.8
  path:
    waypoints_m: [[0.5, 2.5], [8.0, 2.5], [8.0, -3.0]]
  interference:
    - {kind: fire_hydrant, x_m: 5.0, side: left}
    - {kind: window, x_m: 8.0, side: right}
landmarks:
  group_spacing_m: 2.0
  first_group_m: 1.0
agv:
  start: {x_m: 1.0, y_m: 2.5, yaw_deg: 0.0}
