"""Control: path geometry and the track-speed controllers.

Pure NumPy (and python-control for analysis). This package never imports MuJoCo (a test enforces
it): it is the code that would run on the AGV's on-board computer.
"""
