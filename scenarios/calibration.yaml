# A lens unit as it comes from the factory: its centre and focal length are a little off the
# nominal ones (centre of the image, f from the 185° field of view fitting 576 px). Run
#   agvsim calibrate scenarios/calibration.yaml
# to recover them from rendered images of a 30-dot target (paper §3).
name: calibration
description: Off-nominal equidistant lens for the calibration demo (agvsim calibrate).
camera:
  lens_model: equidistant
  center_px: [362.7, 286.1]
  focal_px: 181.0
