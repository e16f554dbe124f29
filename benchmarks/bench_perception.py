"""Perception benchmark on rendered frames of a drive down the corridor at 0.6 m/s.

Prints, as medians over the frames (one run):
  tracker     - one colour particle filter step for one beacon (propagate, weigh, resample)
  recogniser  - the full-image recogniser (HSV conversion, both colours, components, filters)
  localiser   - a fix with its covariance from the tracked beacons
  perception  - everything perception does for one frame
and the ratio of the tracker step to its 1 ms target.

Usage: MUJOCO_GL=egl python benchmarks/bench_perception.py [--frames 200] [--particles 200]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from agvsim.loop import Loop
from agvsim.perception.tracker import ColourParticleFilter
from agvsim.scenario import Scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--particles", type=int, default=200)
    args = parser.parse_args()

    scenario = Scenario.model_validate(
        {
            "mode": "manual",
            "duration_s": args.frames * 0.04 + 1,
            "manual": {"schedule": [{"t_s": 0, "left_mps": 0.6, "right_mps": 0.6}]},
            "perception": {"particles": args.particles},
            "corridor": {"interference": [{"kind": "fire_hydrant", "x_m": 5.0}]},
        }
    )
    loop = Loop(scenario, "rendered", np.random.default_rng(0))
    per = loop.onboard.perception
    frames = []
    for _ in range(args.frames):
        tick = loop.tick()
        frames.append((tick.frame.image, [b.uv for b in tick.frame.output.beacons],
                       [b.id for b in tick.frame.output.beacons]))  # fmt: skip
    loop.close()

    rec, loc = per.recogniser, per.localiser
    times: dict[str, list[float]] = {"tracker": [], "recogniser": [], "localiser": []}
    rng = np.random.default_rng(1)
    for image, uvs, ids in frames:
        t0 = time.perf_counter()
        hsv = rec.hsv(image)
        rec.detect(hsv)
        times["recogniser"].append(time.perf_counter() - t0)
        if len(uvs) >= 2:
            t0 = time.perf_counter()
            loc.locate(per._xyz[ids], np.array(uvs))
            times["localiser"].append(time.perf_counter() - t0)
        for uv in uvs:
            pf = ColourParticleFilter(args.particles, rng)
            pf.initialise(hsv, uv, 8.0)
            t0 = time.perf_counter()
            pf.step(hsv, 8.0)
            times["tracker"].append(time.perf_counter() - t0)
    # The whole stack, frame by frame, on a fresh perception with the same frames.
    loop2 = Loop(scenario, "rendered", np.random.default_rng(0))
    per2 = loop2.onboard.perception
    loop2.close()
    whole = []
    for image, _, _ in frames:
        t0 = time.perf_counter()
        per2.process_image(image, 0.0)
        whole.append(time.perf_counter() - t0)
        per2.predict(0.6, 0.6, 0.04)

    def ms(values: list[float]) -> str:
        v = np.array(values) * 1e3
        return f"median {np.median(v):6.3f} ms   p90 {np.percentile(v, 90):6.3f} ms"

    print(f"{args.frames} rendered frames, {args.particles} particles per beacon")
    print(f"tracker     {ms(times['tracker'])}  (per beacon per frame)")
    print(f"recogniser  {ms(times['recogniser'])}  (full image)")
    print(f"localiser   {ms(times['localiser'])}")
    beacons = np.mean([len(u) for _, u, _ in frames])
    print(f"perception  {ms(whole)}  (per frame, {beacons:.1f} beacons)")
    print(f"tracker step / 1 ms target: {np.median(times['tracker']) * 1e3:.2f}")


if __name__ == "__main__":
    main()
