# A 90° left turn in a hall: the path runs 7.5 m along x, turns left and runs 5.5 m along y.
# Landmark groups follow the path round the corner; the AGV slows down, turns on the spot at the
# corner (tracks can) and follows the second leg.
name: l_turn
description: >
  L-shaped path with a 90° corner in an 8 m wide hall; landmark groups every 2 m along the path.
seed: 3
duration_s: 45.0
mode: automatic
corridor:
  length_m: 12.0
  width_m: 8.0
  ceiling_height_m: 2.8
  path:
    waypoints_m: [[0.5, -2.5], [8.0, -2.5], [8.0, 3.0]]
  interference:
    - {kind: fire_hydrant, x_m: 5.0, side: right}
    - {kind: window, x_m: 8.0, side: left}
landmarks:
  group_spacing_m: 2.0
  first_group_m: 1.0
agv:
  start: {x_m: 1.0, y_m: -2.5, yaw_deg: 0.0}
