# The paper's experiment (§6, Fig. 11-13): a tracked AGV in the corridor of a teaching building,
# two-colour landmarks on the ceiling, windows, radiators and fire hydrants around the path. The
# AGV starts 0.3 m left of the planned path, pointing 5° further left, and navigates automatically
# at 0.6 m/s with the incremental PID on K1·θ + K2·r.
name: paper_corridor
description: >
  The paper's corridor experiment: 24 m of corridor with its interference, landmark groups every
  2 m, start 0.3 m off the path and 5° off its heading, automatic navigation at 0.6 m/s.
seed: 7
duration_s: 45.0
mode: automatic
corridor:
  length_m: 24.0
  width_m: 2.4
  ceiling_height_m: 2.8
  interference:
    - {kind: window, x_m: 3.0, side: left}
    - {kind: radiator, x_m: 3.0, side: right}
    - {kind: fire_hydrant, x_m: 6.5, side: right}
    - {kind: window, x_m: 8.5, side: left}
    - {kind: radiator, x_m: 10.5, side: right}
    - {kind: fire_hydrant, x_m: 12.5, side: left}
    - {kind: window, x_m: 14.0, side: left}
    - {kind: radiator, x_m: 16.5, side: right}
    - {kind: fire_hydrant, x_m: 18.5, side: right}
    - {kind: window, x_m: 20.0, side: left}
landmarks:
  group_spacing_m: 2.0
  beacon_separation_m: 0.4
  disc_diameter_m: 0.12
  colours: [{name: red}, {name: blue}]
agv:
  start: {x_m: 1.0, y_m: 0.3, yaw_deg: 5.0}
control:
  base_speed_mps: 0.6
