"""``agvsim render``: one camera frame of a scenario with its ground truth (DESIGN §6)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from agvsim.camera import Camera
from agvsim.errors import InputError
from agvsim.faults import FaultInjector
from agvsim.loop import manual_schedule
from agvsim.outputs import atomic_output_dir
from agvsim.perception.rectify import ceiling_view
from agvsim.runner import versions
from agvsim.scenario import Scenario
from agvsim.sim import Simulation

SNAPSHOT_MARKER_FILES = ("frame.json",)
# The ceiling view written next to the fish-eye image: 5 mm pixels.
RECTIFIED_METRES_PER_PX = 0.005


def render_snapshot(
    scenario: Scenario, out: str | Path, *, time_s: float = 0.0, source: str = "scenario"
) -> dict:
    """Renders the frame at the first control tick at or after ``time_s`` and writes ``out``.

    The scenario's faults in force at that time are in the image (a dropped frame is not: the
    snapshot shows what the camera saw).

    Writes ``fisheye.png`` (RGB), ``rectified.png`` (the metric ceiling-plane view) and
    ``frame.json`` (lens, ``world_from_camera``, landmarks with their ground-truth ``uv``).

    Raises:
        InputError: for a time outside the run, or a time > 0 in a mode this version cannot drive.

    Returns:
        The ``frame.json`` mapping.
    """
    if time_s < 0 or time_s > scenario.duration_s:
        raise InputError(source, "--time", f"must lie in [0, duration_s = {scenario.duration_s:g}]")
    if time_s > 0 and scenario.mode != "manual":
        raise InputError(
            source, "mode", "only manual mode can be driven to --time > 0 in this version"
        )
    rng = np.random.default_rng(scenario.seed)
    sim = Simulation(scenario, rng)
    schedule = manual_schedule(scenario)
    camera_rng, fault_rng = rng.spawn(2)
    faults = FaultInjector(scenario.faults, sim, fault_rng)
    while sim.time_s < time_s - 1e-9:
        faults.update(sim.time_s)
        sim.step(*schedule.command(sim.time_s))
    faults.update(sim.time_s)
    conditions = faults.frame(sim.time_s)
    with Camera(sim.model, sim.info.beacons, scenario.camera, camera_rng) as camera:
        frame = camera.capture(sim.data, conditions.extra_noise_std)
        lens = camera.lens
    lm = scenario.landmarks
    face = sim.info.beacons[0]["world_xyz"][2] if sim.info.beacons else lm.mounting_height_m
    ceiling = ceiling_view(
        lens,
        plane_height_m=face - frame.world_from_camera[2, 3],
        metres_per_px=RECTIFIED_METRES_PER_PX,
        width=lens.width,
        height=lens.height,
    )
    info = {
        "t_s": frame.t_s,
        "lens": lens.to_dict(),
        "world_from_camera": frame.world_from_camera.tolist(),
        "landmarks": [
            {
                "id": b["id"],
                "group": b["group"],
                "colour": b["colour"],
                "world_xyz": b["world_xyz"],
                "uv": uv,
            }
            for b, uv in zip(sim.info.beacons, frame.landmarks_uv, strict=True)
        ],
        "rectified": {
            "kind": "ceiling_plane",
            "plane_height_above_lens_m": ceiling.plane_height_m,
            "metres_per_px": ceiling.metres_per_px,
            "origin_m": list(ceiling.origin_m),
            "axes": "columns along camera x (image u), rows along camera y (image v)",
        },
        "seed": scenario.seed,
        "versions": versions(),
    }
    with atomic_output_dir(out, SNAPSHOT_MARKER_FILES) as tmp:
        cv2.imwrite(str(tmp / "fisheye.png"), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
        rectified = ceiling.apply(frame.image)
        cv2.imwrite(str(tmp / "rectified.png"), cv2.cvtColor(rectified, cv2.COLOR_RGB2BGR))
        (tmp / "frame.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return info
