"""Perception: what would run on the AGV's image processor.

Pure NumPy/OpenCV. This package never imports MuJoCo (a test enforces it), so the same code can run
on recorded or real images.
"""
