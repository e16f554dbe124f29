"""Perception benchmark: rendered frames of a drive down the corridor at 0.6 m/s, and the
analytic sensor's frames of a scenario.

Rendered part, medians over the frames (one run):
  tracker     - one colour particle filter step for one beacon (propagate, weigh, resample)
  recogniser  - the full-image recogniser (HSV conversion, both colours, components, filters)
  localiser   - a fix with its covariance from the tracked beacons
  perception  - everything perception does for one frame
and the ratio of the tracker step to its 1 ms target.

Analytic part (the scenario's perception calls recorded once, then replayed), as ratios
measured in this one run, variants interleaved, min/median over the rounds:
  perception  - everything perception does for one analytic frame (µs per frame)
  localiser   - the analytic covariance against numerical differences (2n extra pose solves
                and a forward-difference lens Jacobian, the method it replaced), same fixes
  EKF         - PoseFilter predict + update against filterpy's ExtendedKalmanFilter

Usage: MUJOCO_GL=egl python benchmarks/bench_perception.py [--frames 200] [--particles 200]
       [--part rendered|analytic|all] [--scenario scenarios/paper_corridor.yaml] [--rounds 5]
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from agvsim.control.path import wrap_angle
from agvsim.loop import Loop
from agvsim.perception.backend import BackEnd, eq6, kabsch
from agvsim.perception.frame_rows import DetectionRows
from agvsim.perception.onboard_core import propagate
from agvsim.perception.pipeline import Perception, process_rows
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter
from agvsim.perception.rectify import pixels_to_plane
from agvsim.perception.tracker import ColourParticleFilter
from agvsim.scenario import Scenario, load_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--particles", type=int, default=200)
    parser.add_argument("--part", choices=("rendered", "analytic", "all"), default="all")
    parser.add_argument("--scenario", default="scenarios/paper_corridor.yaml")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    if args.part in ("rendered", "all"):
        rendered(args)
    if args.part in ("analytic", "all"):
        analytic(args)


def rendered(args: argparse.Namespace) -> None:
    """The rendered part (medians over the frames)."""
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
        frames.append(
            (
                tick.frame.image,
                [b.uv for b in tick.frame.output.beacons],
                [b.id for b in tick.frame.output.beacons],
            )
        )
    loop.close()

    rec, loc = per.recogniser, per.backend
    times: dict[str, list[float]] = {"tracker": [], "recogniser": [], "localiser": []}
    rng = np.random.default_rng(1)
    for image, uvs, ids in frames:
        t0 = time.perf_counter()
        hsv = rec.hsv(image)
        rec.detect(hsv)
        times["recogniser"].append(time.perf_counter() - t0)
        if len(uvs) >= 2:
            t0 = time.perf_counter()
            loc.locate(per.backend.xyz[ids], np.array(uvs))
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
        per2.pose_filter.predict(0.6, 0.6, 0.04)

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


def _numerical_locate(
    loc: BackEnd, pixel_std_px: float, world_xyz: np.ndarray, uv: np.ndarray
) -> PoseEstimate:
    """The reference: the pose, its covariance by numerical differences (2n extra pose solves)."""
    n, eps, h = len(uv), 0.05, 1e-4
    shifted = np.concatenate([uv, uv + np.array([eps, 0.0]), uv + np.array([0.0, eps])])
    plane = pixels_to_plane(
        loc.mount.lens, shifted, np.tile(world_xyz[:, 2], 3) - loc.mount.height_m
    )
    cam, jac = plane[:n], np.stack([plane[n : 2 * n] - plane[:n], plane[2 * n :] - plane[:n]], 2)
    jac = jac / eps
    world = world_xyz[:, :2]

    def solve(c: np.ndarray) -> np.ndarray:  # the pose alone, as the localiser finds it
        if n == 2:
            x0, y0, theta = eq6(*world[0], *world[1], *c[0], *c[1])
        else:
            x0, y0, theta, *_ = kabsch(np.ascontiguousarray(world), np.ascontiguousarray(c))
            theta = wrap_angle(theta)
        return loc.mount.body_from_camera_xy(np.array([x0, y0]), theta)

    pose = solve(cam)
    cov = np.zeros((3, 3))
    for i in range(n):
        grad = np.empty((3, 2))
        for j in range(2):
            moved = cam.copy()
            moved[i, j] += h
            diff = solve(moved) - pose
            diff[2] = wrap_angle(diff[2])
            grad[:, j] = diff / h
        d_pose_d_px = grad @ jac[i]
        cov += d_pose_d_px @ d_pose_d_px.T
    return PoseEstimate(pose, pixel_std_px**2 * cov, n)


class _FilterpyPoseFilter:
    """PoseFilter's model through filterpy's ExtendedKalmanFilter (the reference)."""

    def __init__(self, start: PoseEstimate, like: PoseFilter) -> None:
        from filterpy.kalman import ExtendedKalmanFilter

        self.like = like
        self.ekf = ExtendedKalmanFilter(dim_x=3, dim_z=3)
        self.ekf.x, self.ekf.P = start.pose.reshape(3, 1).copy(), start.cov.copy()

    def predict(self, vl: float, vr: float, dt: float) -> None:
        ekf, m = self.ekf, self.like
        v, w = 0.5 * (vl + vr), (vr - vl) / m.gauge
        mid = float(ekf.x[2, 0]) + 0.5 * w * dt
        ekf.x = np.array(propagate(*ekf.x.ravel().tolist(), vl, vr, dt, m.gauge)).reshape(3, 1)
        f = np.array([[1, 0, -v * math.sin(mid) * dt], [0, 1, v * math.cos(mid) * dt], [0, 0, 1]])
        sv = (m.speed_noise * abs(v) + m.slip_noise * abs(vr - vl)) * dt + 1e-4
        sw = m.yaw_rate_noise * dt + 0.5 * abs(w) * dt
        walk = m.random_walk_m**2 * dt
        q = np.diag(
            [
                (sv * math.cos(mid)) ** 2 + walk + 1e-8,
                (sv * math.sin(mid)) ** 2 + walk + 1e-8,
                sw**2 + m.random_walk_rad**2 * dt,
            ]
        )
        ekf.P = f @ ekf.P @ f.T + q

    def update(self, fix: PoseEstimate) -> None:
        def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            r = a - b
            r[2, 0] = wrap_angle(float(r[2, 0]))
            return r

        self.ekf.update(
            fix.pose.reshape(3, 1),
            HJacobian=lambda _x: np.eye(3),
            Hx=lambda x: x,
            R=fix.cov + np.eye(3) * 1e-10,
            residual=residual,
        )
        self.ekf.x[2, 0] = wrap_angle(float(self.ekf.x[2, 0]))


def _recorded(scenario) -> tuple[list[tuple[str, tuple]], list[tuple]]:
    """A single analytic run's perception calls (each period's prediction, each frame), in order.

    Returns:
        (calls, made): ("p", (left, right, dt)) and ("d", (candidates, t_s)), and the arguments
        the run's perception was built with.
    """
    from agvsim import loop  # the loop builds the on-board perception
    from agvsim.onboard import OnboardComputer
    from agvsim.plant.sensing import candidates_of
    from agvsim.tools.runner import run_scenario

    period = scenario.timing.control_period_s
    calls: list[tuple[str, tuple]] = []
    made: list[tuple] = []
    build, perceive = loop.build_perception, loop.perceive_frames
    odometry = OnboardComputer.odometry

    def recording(*a):  # the run's perception, as built
        per = build(*a)
        made.append((per.map, per.mount, per.recogniser, per.settings, per.estimate))
        return per

    def frames(computers, stamps, worlds, *rest):  # a single run's frame: its one row
        calls.append(("d", (candidates_of(worlds[0], 0), stamps[0])))
        return perceive(computers, stamps, worlds, *rest)

    def reading(self, t_read, left, right):  # the EKF's prediction with each period's reading
        calls.append(("p", (left, right, period)))
        return odometry(self, t_read, left, right)

    loop.build_perception, loop.perceive_frames = recording, frames
    OnboardComputer.odometry = reading
    try:
        run_scenario(scenario, sensor="analytic")
    finally:
        loop.build_perception, loop.perceive_frames = build, perceive
        OnboardComputer.odometry = odometry
    return calls, made


def analytic(args: argparse.Namespace) -> None:
    """The analytic part: a scenario's perception calls, recorded once and replayed."""
    scenario = load_scenario(args.scenario)
    calls, made = _recorded(scenario)
    frames = sum(kind == "d" for kind, _ in calls)
    fixes: list[tuple[np.ndarray, np.ndarray]] = []
    updates: list[tuple] = []

    def replay(record: bool) -> float:
        per = Perception(*made[0], np.random.default_rng(0))
        t0 = time.perf_counter()
        for kind, x in calls:
            if kind == "p":
                per.pose_filter.predict(*x)
                if record:
                    updates.append(("p", x))
                continue
            (out,), _ = process_rows([per], DetectionRows.of_candidates([x[0]]), [x[1]], None, True)
            if record and out.fix is not None and not out.relocalised:
                ids = [b.id for b in out.beacons]
                fixes.append((per.backend.xyz[ids], np.array([b.uv for b in out.beacons])))
                updates.append(("u", (out.fix,)))
        return (time.perf_counter() - t0) / frames

    replay(record=True)
    settings = made[0][3]
    loc = BackEnd(made[0][0], made[0][1], 0.0, settings.pixel_std_px, settings.track_groups)

    def localise(fn) -> float:
        t0 = time.perf_counter()
        for world, uv in fixes:
            fn(world, uv)
        return (time.perf_counter() - t0) / len(fixes)

    def ekf(make) -> float:
        f = make()
        t0 = time.perf_counter()
        for kind, x in updates:
            (f.predict if kind == "p" else f.update)(*x)
        return (time.perf_counter() - t0) / frames

    start = made[0][4]
    kw = {
        "effective_gauge_m": made[0][3].effective_gauge_m,
        "slip_noise": made[0][3].slip_noise,
        "random_walk_m": made[0][3].random_walk_m,
        "random_walk_rad": made[0][3].random_walk_rad,
    }
    results: dict[str, list[float]] = {k: [] for k in ("frame", "loc", "loc_num", "ekf", "ekf_fp")}
    for _ in range(args.rounds):
        results["frame"].append(replay(record=False))
        results["loc"].append(localise(loc.locate))
        results["loc_num"].append(
            localise(lambda w, u: _numerical_locate(loc, settings.pixel_std_px, w, u))
        )
        results["ekf"].append(ekf(lambda: PoseFilter(start, **kw)))
        results["ekf_fp"].append(ekf(lambda: _FilterpyPoseFilter(start, PoseFilter(start, **kw))))

    def us(key: str) -> str:
        v = results[key]
        return f"min {min(v) * 1e6:6.1f} µs  median {statistics.median(v) * 1e6:6.1f} µs"

    def ratio(a: str, b: str) -> str:
        ra, rb = results[a], results[b]
        return f"{min(ra) / min(rb):.3f} / {statistics.median(ra) / statistics.median(rb):.3f}"

    print(
        f"{scenario.name}, analytic sensor: {frames} frames, {len(fixes)} fixes, "
        f"{args.rounds} rounds"
    )
    print(f"perception  {us('frame')}  per frame (predict + process_rows of one)")
    print(f"localiser   {us('loc')}  per fix; numerical differences {us('loc_num')}")
    print(f"            analytic / numerical (min / median): {ratio('loc', 'loc_num')}")
    print(f"EKF         {us('ekf')}  per frame; filterpy {us('ekf_fp')}")
    print(f"            PoseFilter / filterpy (min / median): {ratio('ekf', 'ekf_fp')}")


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("perception", main, ("tracker ", "recogniser", "perception ", "EKF"))
