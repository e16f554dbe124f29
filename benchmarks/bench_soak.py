"""Soak benchmark: many ``AgvSim/Corridor-v0`` episodes in one process, watching for leaks.

Runs analytic episodes, then rendered ones, in one process. Each phase resets one env many times
(as RL does), then makes and closes a fresh env for a few more episodes (leaks in construction).
The policy steers on the observation; every tenth episode ends with a ``render()`` (analytic:
the third-person view, a MuJoCo renderer made for the episode; rendered: the fish-eye frame).
After every episode, after ``gc.collect()``, it samples resident memory, file descriptors,
threads, open fish-eye renderers and live EGL contexts. Per phase it prints steps/s, RSS after the
warm-up episodes (the first 5 %) and at the end, the largest growth after warm-up, and the counts
at start and end; then PASS/FAIL against the criteria: RSS growth after warm-up of at most 50 MB
in each phase, no renderer or EGL context left after ``close()``, file descriptors back to their
count. Exits 1 on a FAIL.

Usage: MUJOCO_GL=egl python benchmarks/bench_soak.py [--analytic 500] [--rendered 50]
    [--analytic-steps 100] [--rendered-steps 40] [--fresh-analytic 20] [--fresh-rendered 5]
    [--view-every 10] [--csv samples.csv]
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import gc
import math
import os
import sys
import time
from dataclasses import dataclass, field

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import mujoco
import numpy as np

import agvsim  # noqa: F401  (registers AgvSim/Corridor-v0)
from agvsim.plant.camera import open_renderers

ENV_ID = "AgvSim/Corridor-v0"
MAX_GROWTH_MB = 50.0
PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass(frozen=True)
class Sample:
    """Process resources at one instant (after ``gc.collect()``)."""

    rss_mb: float
    fds: int
    threads: int
    renderers: int
    gl_contexts: int


def live_gl_contexts() -> int:
    """EGL contexts made and not yet freed: fish-eye renderers and MuJoCo ``Renderer`` views.

    ``mujoco.egl.GLContext.free`` sets its ``_context`` to None; a freed one still referenced is
    not counted.
    """
    return sum(
        1
        for o in gc.get_objects()
        if issubclass(type(o), mujoco.GLContext) and getattr(o, "_context", None)
    )


def sample() -> Sample:
    gc.collect()
    with open("/proc/self/statm") as f:
        rss_pages = int(f.read().split()[1])
    return Sample(
        rss_mb=rss_pages * PAGE_MB,
        fds=len(os.listdir("/proc/self/fd")),
        threads=len(os.listdir("/proc/self/task")),
        renderers=open_renderers(),
        gl_contexts=live_gl_contexts(),
    )


def steer(obs: np.ndarray) -> np.ndarray:
    """A P-controller on the state observation (heading error, cross-track error)."""
    return np.clip([-1.5 * obs[0] - 3.0 * obs[1]], -1.0, 1.0).astype(np.float32)


@dataclass
class Phase:
    """One sensor's episodes and what was sampled after each."""

    sensor: str
    max_steps: int
    period_s: float
    warmup: int
    before: Sample
    samples: list[Sample] = field(default_factory=list)
    steps: int = 0
    terminated: int = 0
    step_s: float = 0.0
    reset_s: float = 0.0
    views: int = 0
    view_s: float = 0.0
    wall_s: float = 0.0
    after_close: Sample | None = None

    @property
    def episodes(self) -> int:
        return len(self.samples)

    @property
    def baseline(self) -> Sample:
        """The sample after the warm-up episodes."""
        return self.samples[self.warmup - 1]

    @property
    def growth_mb(self) -> float:
        """Largest RSS above the baseline over the episodes after warm-up."""
        return max(s.rss_mb for s in self.samples[self.warmup - 1 :]) - self.baseline.rss_mb

    @property
    def trend_mb_per_100(self) -> float:
        """Least-squares slope of RSS over the episodes after warm-up, MB per 100 episodes."""
        rss = [s.rss_mb for s in self.samples[self.warmup - 1 :]]
        if len(rss) < 3:
            return 0.0
        return 100.0 * float(np.polyfit(np.arange(len(rss)), rss, 1)[0])


def run_episode(env: gym.Env, phase: Phase, seed: int, view: bool) -> None:
    """One episode; samples after its last step, before the view (alive until the next reset)."""
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    t1 = time.perf_counter()
    done, n = False, 0
    while not done:
        obs, _, terminated, truncated, _ = env.step(steer(obs))
        n += 1
        done = terminated or truncated
    t2 = time.perf_counter()
    phase.samples.append(sample())
    if view:
        # Analytic: the third-person view, a MuJoCo renderer that the next reset frees.
        t3 = time.perf_counter()
        env.render()
        phase.view_s += time.perf_counter() - t3
        phase.views += 1
    phase.reset_s += t1 - t0
    phase.step_s += t2 - t1
    phase.steps += n
    phase.terminated += int(terminated)


def run_phase(
    sensor: str, episodes: int, fresh: int, max_steps: int, seed0: int, view_every: int
) -> Phase:
    """``episodes`` on one env, then ``fresh`` more each on a new env; samples after each."""

    def make() -> gym.Env:
        return gym.make(ENV_ID, sensor=sensor, render_mode="rgb_array", max_episode_steps=max_steps)

    before = sample()
    t0 = time.perf_counter()
    env = make()
    period_s = env.unwrapped.scenario.timing.control_period_s
    warmup = max(1, math.ceil(0.05 * (episodes + fresh)))
    phase = Phase(sensor, max_steps, period_s, warmup, before)
    for i in range(episodes):
        run_episode(env, phase, seed0 + i, i % view_every == 0)
    env.close()
    for i in range(fresh):
        env = make()
        run_episode(env, phase, seed0 + episodes + i, i % view_every == 0)
        env.close()
    phase.wall_s = time.perf_counter() - t0
    del env  # the last (closed) env goes too before the final sample
    phase.after_close = sample()
    return phase


def report(phase: Phase, reused: int) -> None:
    b, end, closed = phase.baseline, phase.samples[-1], phase.after_close
    fresh = phase.episodes - reused
    print(
        f"{phase.sensor}: {reused} episodes on one env + {fresh} on fresh envs, at most "
        f"{phase.max_steps} steps ({phase.max_steps * phase.period_s:g} s simulated) each; "
        f"mean {phase.steps / phase.episodes:.0f} steps, {phase.terminated} terminated early"
    )
    with_resets = phase.steps / (phase.reset_s + phase.step_s)
    view_ms = 1e3 * phase.view_s / max(phase.views, 1)
    print(
        f"  {with_resets:6.0f} steps/s with resets ({phase.steps / phase.step_s:.0f} stepping "
        f"only), reset {1e3 * phase.reset_s / phase.episodes:.0f} ms mean, render() "
        f"{view_ms:.0f} ms mean ({phase.views} calls), {phase.wall_s:.0f} s wall in all"
    )
    print(
        f"  RSS before {phase.before.rss_mb:.1f} MB, after warm-up ({phase.warmup} episodes) "
        f"{b.rss_mb:.1f} MB, at end {end.rss_mb:.1f} MB, after close {closed.rss_mb:.1f} MB; "
        f"max growth after warm-up {phase.growth_mb:+.1f} MB, "
        f"trend {phase.trend_mb_per_100:+.2f} MB/100 episodes"
    )
    print(
        f"  fds {b.fds} -> {closed.fds}, threads {b.threads} -> {closed.threads}, "
        f"open renderers max {max(s.renderers for s in phase.samples)} during, "
        f"{closed.renderers} after close; EGL contexts max "
        f"{max(s.gl_contexts for s in phase.samples)} during, {closed.gl_contexts} after close"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--analytic", type=int, default=500, help="analytic episodes, one env")
    parser.add_argument("--rendered", type=int, default=50, help="rendered episodes, one env")
    parser.add_argument("--analytic-steps", type=int, default=100, help="episode length")
    parser.add_argument("--rendered-steps", type=int, default=40, help="episode length")
    parser.add_argument("--fresh-analytic", type=int, default=20, help="episodes, env each")
    parser.add_argument("--fresh-rendered", type=int, default=5, help="episodes, env each")
    parser.add_argument("--view-every", type=int, default=10, help="render() every N episodes")
    parser.add_argument("--csv", help="write the per-episode samples to this file")
    args = parser.parse_args()
    if min(args.analytic, args.rendered, args.view_every) < 1:
        parser.error("--analytic, --rendered and --view-every must be at least 1")

    start = sample()
    analytic = run_phase(
        "analytic", args.analytic, args.fresh_analytic, args.analytic_steps, 0, args.view_every
    )
    report(analytic, args.analytic)
    rendered = run_phase(
        "rendered",
        args.rendered,
        args.fresh_rendered,
        args.rendered_steps,
        100_000,
        args.view_every,
    )
    report(rendered, args.rendered)
    end = rendered.after_close
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            out = csv.writer(f)
            out.writerow(["sensor", "episode", *(x.name for x in dataclasses.fields(Sample))])
            for p in (analytic, rendered):
                for i, s in enumerate(p.samples):
                    out.writerow([p.sensor, i, *dataclasses.astuple(s)])
    print(
        f"process: RSS {start.rss_mb:.1f} MB at start, {analytic.baseline.rss_mb:.1f} MB after "
        f"the analytic warm-up, {end.rss_mb:.1f} MB at end; fds {start.fds} -> {end.fds}, "
        f"threads {start.threads} -> {end.threads}"
    )

    checks: list[tuple[bool, str]] = []
    for p in (analytic, rendered):
        closed = p.after_close
        fisheye = closed.renderers - start.renderers
        contexts = closed.gl_contexts - start.gl_contexts
        checks += [
            (
                p.growth_mb <= MAX_GROWTH_MB,
                f"{p.sensor} RSS growth after warm-up {p.growth_mb:+.1f} MB "
                f"(limit {MAX_GROWTH_MB:g} MB)",
            ),
            (
                fisheye == 0 and contexts == 0,
                f"{p.sensor} left open after close: {fisheye} fish-eye renderers, "
                f"{contexts} EGL contexts (limit 0)",
            ),
            (
                closed.fds <= p.baseline.fds,
                f"{p.sensor} file descriptors after close {closed.fds} "
                f"(after warm-up {p.baseline.fds})",
            ),
        ]
    for ok, line in checks:
        print(f"{'PASS' if ok else 'FAIL'}: {line}")
    if not all(ok for ok, _ in checks):
        sys.exit(1)


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("soak", main, ("PASS", "FAIL"))
