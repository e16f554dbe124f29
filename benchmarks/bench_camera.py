"""Camera benchmark: ms per stage of a 720×576 fish-eye frame, ``zone`` and ``full`` side by side.

Both render modes (``camera.render``) run in one process on the same drive down the corridor,
interleaved frame by frame (each frame is drawn by both), so the ratios hold on a loaded machine.
Stages, each the median over the frames:
  render  - one scene update, the faces drawn into one atlas, one read-back
  remap   - the look-up-table warp into the fish-eye image (zone: the cone's bounding box only)
  hsv     - RGB to HSV for the recogniser and the particle filters (zone: the box only)
  detect  - the recogniser over its whole valid zone
  effects - noise, vignetting, exposure and blur (all on; zone: the box only)
  truth   - analytic beacon pixels with MuJoCo ray casts for occlusion
and the frame (render + remap + hsv, effects off) with the ratio to the 25 fps the camera needs.
Then the realistic look (scenarios/paper_corridor_realistic_look.yaml: textures, fittings with
their light sources, daylight, clutter, pedestrians, auto-exposure and blooming;
docs/appearance.md) beside the plain look, both in ``zone`` on the same drive, interleaved: the
frame as the rendered sensor makes it (render, remap, camera response, HSV) and the ratio.

Usage: MUJOCO_GL=egl python benchmarks/bench_camera.py [--frames 150]
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from agvsim.constants import SCENARIOS_DIR
from agvsim.perception.recogniser import Recogniser
from agvsim.perception_setup import build_perception
from agvsim.plant.camera import Camera
from agvsim.plant.ground_truth import beacon_ground_truth
from agvsim.plant.image_effects import ImageEffects
from agvsim.plant.sim import Simulation
from agvsim.run_plan import plan_run
from agvsim.scenario import CameraEffects, Scenario, load_scenario

STAGES = ("render", "remap", "hsv", "detect", "effects", "truth", "frame")
_buffers: dict[int, np.ndarray] = {}


def _frame(cam: Camera, rec: Recogniser, effects: ImageEffects, sim: Simulation) -> list[float]:
    renderer = cam.renderer
    # As perception does: a zone frame's HSV goes into a buffer kept from frame to frame.
    out = None
    if cam.box is not None:
        shape = (cam.lens.height, cam.lens.width, 3)
        out = _buffers.setdefault(id(cam), np.zeros(shape, np.uint8))
    t0 = time.perf_counter()
    atlas = renderer._draw_faces(sim.data, segmentation=False)
    t1 = time.perf_counter()
    image = renderer.remap(atlas)
    t2 = time.perf_counter()
    hsv = rec.hsv(image, cam.box, out)
    t3 = time.perf_counter()
    rec.detect(hsv)
    t4 = time.perf_counter()
    effects.apply(image, 0.0, cam.box)
    t5 = time.perf_counter()
    beacon_ground_truth(
        sim.model, sim.data, cam.lens, renderer.world_from_camera(sim.data), sim.info.beacons
    )
    t6 = time.perf_counter()
    rec.hsv(renderer.render(sim.data), cam.box, out)
    t7 = time.perf_counter()
    return [1e3 * d for d in (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6)]


def _look_frame(cam: Camera, rec: Recogniser, sim: Simulation) -> float:
    """ms of one frame as the rendered sensor makes it: render, remap, response, HSV."""
    out = _buffers.setdefault(id(cam), np.zeros((cam.lens.height, cam.lens.width, 3), np.uint8))
    t0 = time.perf_counter()
    image = cam.renderer.render(sim.data)
    if cam.response is not None:
        image = cam.response.apply(image, cam.box)
    rec.hsv(image, cam.box, out)
    return 1e3 * (time.perf_counter() - t0)


def bench_looks(frames: int) -> None:
    """The realistic look's frame time beside the plain one's (zone, one process, interleaved)."""
    looks = {
        "plain": load_scenario(SCENARIOS_DIR / "paper_corridor.yaml", ["mode=manual"]),
        "realistic": load_scenario(
            SCENARIOS_DIR / "paper_corridor_realistic_look.yaml", ["mode=manual"]
        ),
    }
    sims, cams, recs = {}, {}, {}
    for look, sc in looks.items():
        sim = sims[look] = Simulation(sc, np.random.default_rng(0))
        recs[look] = build_perception(
            plan_run(sc, "rendered"), sim.model, sim.info.beacons, np.random.default_rng(3)
        ).recogniser
        cams[look] = Camera(
            sim.model,
            sim.info.beacons,
            sc.camera,
            np.random.default_rng(1),
            zone_rad=math.radians(sc.perception.valid_zone_deg),
            appearance=sc.appearance,
        )
    times: dict[str, list[float]] = {look: [] for look in looks}
    for look in looks:  # warm-up
        for _ in range(5):
            _look_frame(cams[look], recs[look], sims[look])
    for i in range(frames):
        order = list(looks) if i % 2 == 0 else list(looks)[::-1]
        for look in order:
            sims[look].step(0.6, 0.6)
            times[look].append(_look_frame(cams[look], recs[look], sims[look]))
    for cam in cams.values():
        cam.close()
    plain, real = (float(np.median(times[k])) for k in ("plain", "realistic"))
    geoms = {k: s.model.ngeom for k, s in sims.items()}
    print(f"look (zone, paper corridor; median ms over {frames} frames, p90 in brackets)")
    for look, ms in (("plain", plain), ("realistic", real)):
        p90 = np.percentile(times[look], 90)
        print(f"{look:9s} {ms:7.2f} ({p90:6.2f})  {geoms[look]} geoms")
    print(f"realistic / plain: {real / plain:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    args = parser.parse_args()

    scenario = Scenario(
        mode="manual",
        corridor={
            "interference": [{"kind": "window", "x_m": 4.0}, {"kind": "fire_hydrant", "x_m": 9.0}]
        },
    )
    sim = Simulation(scenario, np.random.default_rng(0))
    plan = plan_run(scenario, "rendered")
    rec = build_perception(plan, sim.model, sim.info.beacons, np.random.default_rng(3))
    rec = rec.recogniser
    zone = math.radians(scenario.perception.valid_zone_deg)
    cams = {
        "zone": Camera(
            sim.model, sim.info.beacons, scenario.camera, np.random.default_rng(1), zone_rad=zone
        ),
        "full": Camera(sim.model, sim.info.beacons, scenario.camera, np.random.default_rng(1)),
    }
    effects = ImageEffects(
        CameraEffects(noise_std=3.0, vignetting=0.3, exposure_gain=0.9, blur_sigma_px=0.7),
        cams["full"].lens,
        np.random.default_rng(2),
    )
    times = {mode: {s: [] for s in STAGES} for mode in cams}
    for cam in cams.values():  # warm-up: shader compilation, caches
        for _ in range(5):
            cam.renderer.render(sim.data)
    for i in range(args.frames):
        sim.step(0.6, 0.6)
        order = list(cams) if i % 2 == 0 else list(cams)[::-1]
        for mode in order:
            for stage, ms in zip(STAGES, _frame(cams[mode], rec, effects, sim), strict=True):
                times[mode][stage].append(ms)
    layouts = {mode: cam.renderer.layout for mode, cam in cams.items()}
    for cam in cams.values():
        cam.close()

    print(f"lens f = {cams['full'].lens.focal_px:.1f} px/rad; {sim.model.ngeom} geoms in the world")
    for mode, lay in layouts.items():
        faces = ", ".join(f"{f.name} {f.width}x{f.height}" for f in lay.faces)
        cone = "185°" if lay.max_theta is None else f"θ ≤ {math.degrees(lay.max_theta):.0f}°"
        r0, r1, c0, c1 = lay.box
        atlas = f"{lay.atlas_width}x{lay.atlas_height}"
        print(
            f"{mode}: {cone}, faces at f = {lay.focal:.1f} px: {faces}; atlas {atlas}; "
            f"remap box {c1 - c0}x{r1 - r0}"
        )
    print(f"median ms over {args.frames} frames (p90 in brackets); zone / full")
    print(f"{'stage':8s} {'zone':>16s} {'full':>16s}   ratio")
    for stage in STAGES:
        z, f = (np.array(times[m][stage]) for m in ("zone", "full"))
        zm, fm = float(np.median(z)), float(np.median(f))
        zp, fp = np.percentile(z, 90), np.percentile(f, 90)
        print(f"{stage:8s} {zm:7.2f} ({zp:6.2f}) {fm:7.2f} ({fp:6.2f})   {zm / fm:5.2f}")
    for mode in ("zone", "full"):
        frame = float(np.median(times[mode]["frame"]))
        print(
            f"{mode} frame: {frame:.2f} ms = {1e3 / frame:.0f} fps = {1e3 / frame / 25:.1f}x 25 fps"
        )
    bench_looks(args.frames)


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("camera", main, ("zone frame", "full frame", "realistic / plain"))
