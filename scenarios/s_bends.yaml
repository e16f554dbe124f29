# S-bends in a hall: the path swings 1 m left and back twice, through bends of 14° that the AGV
# drives through without stopping (corners sharper than 20° are spot turns). Landmark groups follow
# the path.
name: s_bends
description: >
  S-shaped path (four 14° bends, 1 m lateral swings) in a 6 m wide hall; landmark groups every
  2 m along the path; start 0.3 m off the path.
seed: 11
duration_s: 50.0
mode: automatic
corridor:
  length_m: 26.0
  width_m: 6.0
  ceiling_height_m: 2.8
  path:
    waypoints_m: [[0.5, 0.0], [4.0, 0.0], [8.0, 1.0], [12.0, 1.0], [16.0, 0.0], [20.0, 0.0], [24.0, 1.0]]
  interference:
    - {kind: window, x_m: 6.0, side: left}
    - {kind: fire_hydrant, x_m: 14.0, side: right}
landmarks:
  group_spacing_m: 2.0
  first_group_m: 1.0
agv:
  start: {x_m: 1.0, y_m: 0.3, yaw_deg: 0.0}
