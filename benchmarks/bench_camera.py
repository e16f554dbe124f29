"""Camera benchmark: ms per stage of a 720×576 fish-eye frame, and frames per second.

Stages, each the median over the frames of a drive down the corridor:
  render  - one scene update, the five cube faces drawn into one atlas, one read-back
  remap   - the look-up-table warp into the fish-eye image (one cv2.remap)
  effects - noise, vignetting, exposure and blur (all on)
  truth   - analytic beacon pixels with MuJoCo ray casts for occlusion
and the full frame (render + remap, effects off) with the ratio to the 25 fps the camera needs.

Usage: MUJOCO_GL=egl python benchmarks/bench_camera.py [--frames 150] [--supersample 1.0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np

from agvsim.camera import Camera, ImageEffects, beacon_ground_truth
from agvsim.scenario import CameraEffects, Scenario
from agvsim.sim import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--supersample", type=float, default=1.0)
    args = parser.parse_args()

    scenario = Scenario(
        mode="manual",
        camera={"face_supersample": args.supersample},
        corridor={
            "interference": [{"kind": "window", "x_m": 4.0}, {"kind": "fire_hydrant", "x_m": 9.0}]
        },
    )
    sim = Simulation(scenario, np.random.default_rng(0))
    cam = Camera(sim.model, sim.info.beacons, scenario.camera, np.random.default_rng(1))
    renderer, lay = cam.renderer, cam.renderer.layout
    effects = ImageEffects(
        CameraEffects(noise_std=3.0, vignetting=0.3, exposure_gain=0.9, blur_sigma_px=0.7),
        cam.lens,
        np.random.default_rng(2),
    )
    stages: dict[str, list[float]] = {
        "render": [],
        "remap": [],
        "effects": [],
        "truth": [],
        "frame": [],
    }
    for _ in range(5):  # warm-up: shader compilation, caches
        renderer.render(sim.data)
    for _ in range(args.frames):
        sim.step(0.6, 0.6)
        t0 = time.perf_counter()
        atlas = renderer._draw_faces(sim.data, segmentation=False)
        t1 = time.perf_counter()
        image = cv2.remap(atlas, lay.map1, lay.map2, cv2.INTER_LINEAR)
        t2 = time.perf_counter()
        effects.apply(image)
        t3 = time.perf_counter()
        beacon_ground_truth(
            sim.model, sim.data, cam.lens, renderer.world_from_camera(sim.data), sim.info.beacons
        )
        t4 = time.perf_counter()
        renderer.render(sim.data)
        t5 = time.perf_counter()
        for name, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4), strict=True):
            stages[name].append(dt * 1e3)
    cam.close()

    faces = ", ".join(f"{f.name} {f.width}x{f.height}" for f in lay.faces)
    print(f"lens f = {cam.lens.focal_px:.1f} px/rad; faces at f = {lay.focal:.1f} px: {faces}")
    print(f"atlas {lay.atlas_width}x{lay.atlas_height}; {sim.model.ngeom} geoms in the world")
    for name, values in stages.items():
        v = np.array(values)
        print(f"{name:8s} median {np.median(v):6.2f} ms   p90 {np.percentile(v, 90):6.2f} ms")
    frame = float(np.median(stages["frame"]))
    print(
        f"full frame: {frame:.2f} ms median = {1e3 / frame:.0f} fps "
        f"= {1e3 / frame / 25:.1f}x the 25 fps camera"
    )


if __name__ == "__main__":
    main()
