# Faults (docs/faults.md, "Faults, randomisation and safe failure"): the paper corridor for 12 s
# with its two faults. Each fault acts from onset_s for duration_s; summary.json scores each one.
#   agvsim run examples/faults.yaml --sensor analytic --out runs/faults
name: faults_demo
description: The paper's corridor with a beacon hidden under a dark panel, then the light dimmed.
seed: 7
duration_s: 12.0
mode: automatic
agv:
  start: {x_m: 1.0, y_m: 0.1, yaw_deg: 2.0}
faults:
  - {kind: beacon_occluded, onset_s: 4, duration_s: 3, beacon_id: 5}   # a dark panel under it
  - {kind: lighting_dim, onset_s: 8, duration_s: 2, magnitude: 0.3}    # 30 % of the light
