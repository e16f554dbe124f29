# Fig. 13 of the paper, first curve: navigation on the angle deviation alone (K2 = 0). The AGV
# straightens up but never comes back to the path: the lateral offset it started with stays.
name: paper_fig13_angle_only
description: >
  Fig. 13, angle-only control (K2 = 0) from the paper corridor's start: 0.3 m off the path,
  5° off its heading. The heading error is corrected; the lateral offset remains.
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
  # The paper's controller as printed: no turn-rate bound, only the track-speed limit.
  max_turn_rate_dps: null
  K2: 0.0
