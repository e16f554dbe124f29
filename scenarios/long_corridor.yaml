# The paper's corridor at two and a half times its length: 60 m, landmark groups every 2 m, the
# same start 0.3 m off the path and 5° off its heading. Long enough for dead reckoning's drift
# between groups and the filter's behaviour over many hand-overs to show.
name: long_corridor
description: >
  A 60 m straight corridor with the paper corridor's interference repeated; landmark groups every
  2 m, start 0.3 m off the path and 5° off its heading, automatic navigation at 0.6 m/s.
seed: 13
duration_s: 110.0
mode: automatic
corridor:
  length_m: 60.0
  width_m: 2.4
  ceiling_height_m: 2.8
  interference:
    - {kind: window, x_m: 3.0, side: left}
    - {kind: radiator, x_m: 10.5, side: right}
    - {kind: fire_hydrant, x_m: 18.5, side: right}
    - {kind: window, x_m: 26.0, side: left}
    - {kind: fire_hydrant, x_m: 34.5, side: left}
    - {kind: radiator, x_m: 42.5, side: right}
    - {kind: window, x_m: 50.0, side: left}
landmarks:
  group_spacing_m: 2.0
agv:
  start: {x_m: 1.0, y_m: 0.3, yaw_deg: 5.0}
control:
  base_speed_mps: 0.6
