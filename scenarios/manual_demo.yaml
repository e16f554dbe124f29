# Manual mode (paper §2.1, mode 3): the operator drives the AGV by remote control, open loop.
# Straight at 0.6 m/s, a gentle left curve, back to straight, a slow right correction, stop.
name: manual_demo
description: >
  Remote-control drive down the paper's corridor: straight at 0.6 m/s, a gentle left curve,
  a right correction and a stop. No perception or navigation runs in manual mode.
seed: 1
duration_s: 20.0
mode: manual
corridor:
  length_m: 24.0
  width_m: 2.4
  ceiling_height_m: 2.8
  interference:
    - {kind: window, x_m: 4.0, side: left}
    - {kind: radiator, x_m: 4.0, side: right}
    - {kind: fire_hydrant, x_m: 9.0, side: right}
    - {kind: window, x_m: 12.0, side: left}
    - {kind: radiator, x_m: 15.0, side: right}
    - {kind: fire_hydrant, x_m: 18.5, side: left}
agv:
  start: {x_m: 1.0, y_m: 0.0, yaw_deg: 0.0}
manual:
  schedule:
    - {t_s: 0.0, left_mps: 0.6, right_mps: 0.6}
    - {t_s: 5.0, left_mps: 0.55, right_mps: 0.65}
    - {t_s: 7.0, left_mps: 0.6, right_mps: 0.6}
    - {t_s: 9.0, left_mps: 0.65, right_mps: 0.55}
    - {t_s: 11.0, left_mps: 0.6, right_mps: 0.6}
    - {t_s: 18.0, left_mps: 0.0, right_mps: 0.0}
