# Semi-automatic mode (paper §2.1, mode 2): automatic navigation, and the operator presses the
# AGV's buttons: stop at 6 s, resume at 10 s, slow down to 0.4 m/s at 14 s.
name: semi_automatic
description: >
  Automatic navigation with operator buttons: stop at 6 s, resume at 10 s, speed 0.4 m/s at 14 s.
seed: 11
duration_s: 45.0
mode: semi_automatic
corridor:
  length_m: 16.0
  width_m: 2.4
  ceiling_height_m: 2.8
agv:
  start: {x_m: 1.0, y_m: 0.1, yaw_deg: 0.0}
semi_automatic:
  commands:
    - {t_s: 6.0, action: stop}
    - {t_s: 10.0, action: resume}
    - {t_s: 14.0, action: set_speed, speed_mps: 0.4}
