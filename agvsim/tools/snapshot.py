"""``agvsim render``: one camera frame of a scenario with its ground truth.

Its output contract: docs/architecture.md#outputs.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from agvsim.errors import InputError
from agvsim.loop import Loop
from agvsim.outputs import atomic_output_dir, check_output_dir
from agvsim.perception.rectify import ceiling_view
from agvsim.plant.camera import Camera
from agvsim.plant.reality import sensed_world
from agvsim.scenario import Scenario
from agvsim.tools.runner import versions

SNAPSHOT_MARKER_FILES = ("frame.json",)
# The ceiling view written next to the fish-eye image: 5 mm pixels.
RECTIFIED_METRES_PER_PX = 0.005


def render_snapshot(
    scenario: Scenario,
    out: str | Path,
    *,
    time_s: float = 0.0,
    sensor: str | None = "rendered",
    source: str = "scenario",
) -> dict:
    """Renders the frame at the first control tick at or after ``time_s`` and writes ``out``.

    The AGV gets there as ``agvsim run`` would take it: a closed-loop run of the scenario (any
    mode) with the same seed, navigating by ``sensor`` (manual mode needs none: its schedule
    drives it open loop). The scenario's faults in force at that time are in the image (a dropped
    frame is not: the snapshot shows what the camera saw).

    Writes ``fisheye.png`` (RGB), ``rectified.png`` (the metric ceiling-plane view) and
    ``frame.json`` (lens, ``world_from_camera``, landmarks with their ground-truth ``uv``).

    Raises:
        InputError: for a time outside the run, a navigating mode without a sensor, or an
            output directory that cannot be written (checked before the run).

    Returns:
        The ``frame.json`` mapping.
    """
    if not 0 <= time_s <= scenario.duration_s:
        raise InputError(source, "--time", f"must lie in [0, duration_s = {scenario.duration_s:g}]")
    if scenario.mode == "manual":
        sensor = None
    elif sensor is None:
        raise InputError(
            source, "--sensor", f"mode '{scenario.mode}' navigates by the camera: it needs a sensor"
        )
    check_output_dir(out, SNAPSHOT_MARKER_FILES, "render")
    rng = np.random.default_rng(scenario.seed)
    loop = Loop(scenario, sensor, rng)
    try:
        while loop.time_s < time_s - 1e-9:
            loop.tick()
    finally:
        loop.close()
    # The plant as the run left it: the same world, the faults in force at the time.
    plant = loop.plant
    sim, world = plant.sim, plant.world
    plant.faults.update(loop.time_s)
    conditions = plant.faults.frame(loop.time_s)
    camera_rng = rng.spawn(1)[0]  # the snapshot's own image noise, apart from the run's
    beacons = plant.beacons  # as installed (the survey error, if any)
    true_camera = sensed_world(world).camera  # the true lens (reality.lens_kb_coeffs)
    with Camera(sim.model, beacons, true_camera, camera_rng, appearance=world.appearance) as camera:
        frame = camera.capture(sim.data, conditions.extra_noise_std)
        lens = camera.lens
    lm = world.landmarks
    face = beacons[0].world_xyz[2] if beacons else lm.mounting_height_m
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
                "id": b.id,
                "group": b.group,
                "colour": b.colour,
                "world_xyz": b.world_xyz,
                "uv": uv,
            }
            for b, uv in zip(beacons, frame.landmarks_uv, strict=True)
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
    with atomic_output_dir(out, SNAPSHOT_MARKER_FILES, "render") as tmp:
        cv2.imwrite(str(tmp / "fisheye.png"), cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR))
        rectified = ceiling.apply(frame.image)
        cv2.imwrite(str(tmp / "rectified.png"), cv2.cvtColor(rectified, cv2.COLOR_RGB2BGR))
        (tmp / "frame.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    return info
