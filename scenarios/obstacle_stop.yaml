# A box stands on the path for a while: the front range sensors see it, the AGV makes a
# protective stop short of it, waits, and resumes once it has been taken away.
name: obstacle_stop
description: >
  Protective stop: a box on the path from the start until t = 14 s; the AGV stops in front of
  it and resumes when it is gone.
seed: 5
duration_s: 45.0
mode: automatic
corridor:
  length_m: 16.0
  width_m: 2.4
  ceiling_height_m: 2.8
  interference:
    - {kind: radiator, x_m: 4.0, side: right}
obstacles:
  - {position_m: [6.5, 0.0], size_m: [0.4, 0.6, 0.5], appear_s: 0.0, disappear_s: 14.0}
agv:
  start: {x_m: 1.0, y_m: 0.0, yaw_deg: 0.0}
control:
  protective_stop_distance_m: 0.5
