"""Env benchmark: analytic ``AgvSim/Corridor-v0``, single and batched, against ``Ant-v5``, one run.

Each env is stepped for the same wall time with fixed actions (Corridor: a steering law on its
observation; Ant: random actions), resetting when an episode ends (the batched env autoresets).
Prints env-steps/s of each and the ratio to Ant-v5 measured in the same process (the targets of
issue 13: single Corridor-v0 >= 0.5x; issue 27's: batched N = 128 >= 6x, on one thread >= 3.5x,
in the hard world >= 4x). The batched env runs its default engine (``batched``: the physics on
``mujoco.batch``'s native threads, each env's sensor and perception, the on-board core's
deliveries and odometry over the N rows at once); N = 128 is also run with one physics thread
(the figure per core), on the ``loops`` engine, and in a hard world (three faults in force and
every randomisation field: :data:`HARD_FAULTS`, :data:`HARD_RANDOMISATION`). Every row with a
bar averages a whole episode of each env, as the physics floor does; ``loops`` runs its share of
the time only. Then where a batched
env-step's time goes: physics (``PlantBatch.step``), the analytic sensor (``PlantBatch.capture``),
the on-board perception (``agvsim.loop.perceive_frames``), the on-board core's two calls,
the rest of the tick, and the task (observation, reward, ends, autoresets); and what starting a run
costs, a new ``Loop`` against ``Loop.reset``.

The ``physics only`` rows are the batch of N plants alone, replaying the commands the batched
env gave them (:class:`PhysicsFloor`): the ceiling of anything on board on this machine.

Usage: python benchmarks/bench_envs.py [--seconds 5] [--sizes 1,32,128]
"""

from __future__ import annotations

import argparse
import functools
import time
from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np

import agvsim  # noqa: F401  (registers AgvSim/Corridor-v0)
from agvsim import run_batch
from agvsim.loop import Loop
from agvsim.perception.onboard_core import OnboardCore
from agvsim.plant.batch import PlantBatch
from agvsim.run_batch import RunBatch

_INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION

# The hard world of issue 27's bar: three faults in force through most of an episode and every
# randomisation field (the appearance's look and clutter included).
HARD_FAULTS = (
    "faults=[{kind: track_slip, magnitude: 0.1, onset_s: 2, duration_s: 20},"
    " {kind: odometry_bias, magnitude: 0.05, onset_s: 6, duration_s: 20},"
    " {kind: dropped_frames, magnitude: 0.2, onset_s: 3, duration_s: 20}]"
)
HARD_RANDOMISATION = {
    "light_scale": [0.8, 1.2],
    "beacon_rgb_tolerance": 0.05,
    "camera_noise_std": [0.0, 4.0],
    "focal_scale": [0.98, 1.02],
    "center_offset_px": 2.0,
    "start_offset_m": 0.05,
    "start_yaw_deg": 2.0,
    "appearance": True,
}


def steer(obs: np.ndarray) -> np.ndarray:
    """The steering law of the tests, on one observation (5,) or a batch (N, 5)."""
    o = np.atleast_2d(obs)
    a = np.clip(-1.5 * o[:, :1] - 3.0 * o[:, 1:2], -1, 1).astype(np.float32)
    return a if obs.ndim == 2 else a[0]


class Runner:
    """Steps one env (or vector env) in bursts, keeping count; ends are reset (autoreset).

    ``whole_episode``: the runner goes on, past its share of the time, until every env of the
    batch has ended an episode (and been autoreset), so that its rate is an episode's average:
    the start (the scalar warm-up, the turn onto the path, which takes the sharp turns' finer
    physics step) and the straight run after it in their proportions.
    """

    def __init__(self, env, policy, vector: bool, whole_episode: bool = False) -> None:
        self.env, self.policy, self.vector = env, policy, vector
        self.obs, _ = env.reset(seed=0)
        self.steps, self.wall = 0, 0.0
        self.whole_episode = whole_episode
        self.ended = np.zeros(env.num_envs if vector else 1, bool)

    def needs_more(self, seconds: float) -> bool:
        """Whether this runner has not yet run its share (or its whole episode)."""
        return self.wall < seconds or (self.whole_episode and not self.ended.all())

    def burst(self, seconds: float) -> None:
        env, policy, obs = self.env, self.policy, self.obs
        n = env.num_envs if self.vector else 1
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            if self.vector:
                obs, _, terminated, truncated, _ = env.step(policy(obs))
                self.ended |= terminated | truncated
            else:
                obs, _, terminated, truncated, _ = env.step(policy(obs))
                if terminated or truncated:
                    obs, _ = env.reset()
            steps += n
        self.wall += time.perf_counter() - t0
        self.steps += steps
        self.obs = obs

    @property
    def rate(self) -> float:
        return self.steps / max(self.wall, 1e-9)


class Timers:
    """Wall time spent in a few methods, patched on their classes (or module) while in use."""

    TIMED: ClassVar[dict[str, tuple[object, str]]] = {
        "tick": (RunBatch, "step"),
        "physics (PlantBatch.step)": (PlantBatch, "step"),
        "analytic sensor (PlantBatch.capture)": (PlantBatch, "capture"),
        "perception (on board)": (run_batch, "perceive_frames"),
        "on-board core: deliveries": (OnboardCore, "decide_rows"),
        "on-board core: odometry, EKF": (OnboardCore, "odometry_rows"),
    }

    def __init__(self) -> None:
        self.total = dict.fromkeys(self.TIMED, 0.0)
        self._saved = {}

    def __enter__(self) -> Timers:
        for name, (cls, attr) in self.TIMED.items():
            original = getattr(cls, attr)
            self._saved[name] = original
            setattr(cls, attr, self._timed(name, original))
        return self

    def _timed(self, name, fn):
        total = self.total

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                total[name] += time.perf_counter() - t0

        return wrapper

    def __exit__(self, *exc) -> None:
        for name, (cls, attr) in self.TIMED.items():
            setattr(cls, attr, self._saved[name])


def _small_arrays(model: mujoco.MjModel) -> list[str]:
    """The model's array fields but its assets' (textures, meshes: large, and never changed)."""
    return [
        name
        for name in dir(model)
        if not name.startswith("_")
        and isinstance(getattr(model, name), np.ndarray)
        and getattr(model, name).size < 50_000
    ]


class PhysicsFloor:
    """The physics alone: a batch of N plants replaying what the batched env's physics did.

    ``_record`` runs the batched env through a whole episode of each env (the early finishers
    autoreset and go on, as in the batched rows) and keeps, per tick, the rows stepped and their
    track-speed commands, and each env's state where an episode (re)started on the batch
    (``RunBatch.load``). The runner steps a fresh batch of the same seed through the same
    ticks with :meth:`PlantBatch.step` and nothing else, putting each (re)started env's state
    back where the recording took it (outside the timing; the replay is the recording bit for
    bit but for the ticks around an autoreset), through the whole recording at least (its start,
    the turn onto the path, takes more fine steps than its straight run), and starts over when
    done. Its rate is the ceiling of anything on board on this machine.
    """

    def __init__(self, n: int, threads: int | None = None) -> None:
        self.n, self.threads = n, threads
        self.env = None
        self.ticks, self.loads = self._record()
        self.steps, self.wall, self.k = 0, 0.0, len(self.ticks)
        self.replayed = False
        self.counts: dict[int, int] = {}  # env-ticks by physics steps, of the plants replaced
        self.vector = True

    def _record(self) -> tuple[list, dict[int, list]]:
        envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=self.n)
        obs, _ = envs.reset(seed=0)
        ticks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        loads: dict[int, list[tuple[int, np.ndarray, np.ndarray]]] = {}
        step, load = PlantBatch.step, RunBatch.load

        def record_step(batch, rows, t_s, commands):
            ticks.append((rows.copy(), t_s.copy(), commands.copy()))
            return step(batch, rows, t_s, commands)

        def record_load(ticker, i):
            load(ticker, i)
            sim = ticker.loops[i].plant.sim
            state = np.empty(mujoco.mj_stateSize(sim.model, _INTEGRATION))
            mujoco.mj_getState(sim.model, sim.data, state, _INTEGRATION)
            # The episode's model too (its drawn start pose and what mj_setConst made of it).
            model = [(name, getattr(sim.model, name).copy()) for name in _small_arrays(sim.model)]
            loads.setdefault(len(ticks), []).append((i, state, sim.drive.speeds.copy(), model))

        PlantBatch.step, RunBatch.load = record_step, record_load
        ended = np.zeros(self.n, bool)
        try:
            while not ended.all():
                obs, _, terminated, truncated, _ = envs.step(steer(obs))
                ended |= terminated | truncated
        finally:
            PlantBatch.step, RunBatch.load = step, load
            envs.close()
        return ticks, loads

    def _restart(self) -> None:
        if self.env is not None:
            for k, c in self.plants.physics.ticks_by_steps.items():
                self.counts[k] = self.counts.get(k, 0) + c
            self.env.close()
        kw = {} if self.threads is None else {"physics_threads": self.threads}
        self.env = gym.make_vec("AgvSim/Corridor-v0", num_envs=self.n, **kw)
        self.env.reset(seed=0)
        (self.plants,) = self.env.unwrapped._ticks.plant_batches
        self.k = 0

    def _put_back(self) -> None:
        """The states of the envs whose episode (re)started on the batch before tick k."""
        for i, state, speeds, model in self.loads.get(self.k, ()):
            sim = self.plants.plants[i].sim
            for name, values in model:
                np.copyto(getattr(sim.model, name), values)
            mujoco.mj_setState(sim.model, sim.data, state, _INTEGRATION)
            sim.drive.speeds[:] = speeds

    def needs_more(self, seconds: float) -> bool:
        """Until its share of the time is up and it has replayed the whole recording once."""
        return self.wall < seconds or not self.replayed

    def burst(self, seconds: float) -> None:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            pause = time.perf_counter()
            if self.k >= len(self.ticks):
                self.replayed = self.env is not None
                self._restart()
            self._put_back()
            t0 += time.perf_counter() - pause  # not physics
            rows, t_s, commands = self.ticks[self.k]
            self.plants.step(rows, t_s, commands)
            self.steps += len(rows)
            self.k += 1
        self.wall += time.perf_counter() - t0

    @property
    def rate(self) -> float:
        return self.steps / max(self.wall, 1e-9)

    def share(self) -> str:
        """The straight and the fine-step ticks of the replayed commands."""
        counts = dict(self.counts)
        for k, c in self.plants.physics.ticks_by_steps.items():
            counts[k] = counts.get(k, 0) + c
        total = max(sum(counts.values()), 1)
        return ", ".join(f"{100 * c / total:.1f} % of {k} steps" for k, c in sorted(counts.items()))


def breakdown(n: int) -> None:
    """Where a batched env-step's time goes over a whole episode of each env, µs per env-step."""
    envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=n)
    obs, _ = envs.reset(seed=0)
    steps = 0
    ended = np.zeros(n, bool)
    with Timers() as timers:
        t0 = time.perf_counter()
        while not ended.all():
            obs, _, terminated, truncated, _ = envs.step(steer(obs))
            ended |= terminated | truncated
            steps += n
        wall = time.perf_counter() - t0
    envs.close()
    t = {k: v / steps * 1e6 for k, v in timers.total.items()}
    per = wall / steps * 1e6
    tick = t["tick"]
    parts = tuple(name for name in Timers.TIMED if name != "tick")
    rest = tick - sum(t[name] for name in parts)
    print(f"\nN = {n}: {per:.1f} us per env-step (timers on):")
    for name in parts:
        print(f"  {name:<38}{t[name]:7.1f} us")
    print(f"  {'rest of the tick (faults, truth, ends)':<38}{rest:7.1f} us")
    print(f"  {'task, autoresets (scalar start)':<38}{per - tick:7.1f} us")


def reset_cost(repeats: int = 20) -> None:
    """ms to start a run: a new Loop (compiles the world) against Loop.reset (rewrites it)."""
    scenario = gym.make("AgvSim/Corridor-v0").unwrapped.scenario
    loop = Loop(scenario, "analytic", np.random.default_rng(0))
    loop.reset(np.random.default_rng(0))  # the first reset compiles the pristine copy
    t0 = time.perf_counter()
    for k in range(repeats):
        Loop(scenario, "analytic", np.random.default_rng(k)).close()
    new = (time.perf_counter() - t0) / repeats * 1e3
    t0 = time.perf_counter()
    for k in range(repeats):
        loop.reset(np.random.default_rng(k))
    reset = (time.perf_counter() - t0) / repeats * 1e3
    loop.close()
    ratio = new / reset
    print(f"\nstarting a run: new Loop {new:.1f} ms, Loop.reset {reset:.1f} ms ({ratio:.0f}x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per env")
    parser.add_argument("--sizes", default="1,32,128", help="batch sizes N, comma-separated")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    runners = {"Corridor-v0 (single)": Runner(gym.make("AgvSim/Corridor-v0"), steer, False)}
    for n in sizes:
        envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=n)
        runners[f"Corridor-v0 batched N = {n}"] = Runner(envs, steer, True, whole_episode=True)
    big = max(sizes)
    hard = {"overrides": [HARD_FAULTS], "randomisation": HARD_RANDOMISATION}
    for name, kw in (
        ("1 thread", {"physics_threads": 1}),
        ("loops", {"engine": "loops"}),
        ("3 faults, randomised", hard),
    ):
        envs = gym.make_vec("AgvSim/Corridor-v0", num_envs=big, **kw)
        # The rows with a bar average whole episodes, as the batched rows do (their first
        # seconds alone are the turn onto the path, at the finer physics step); ``loops``, a
        # fifth as fast, runs its share of the time only.
        whole = name != "loops"
        runners[f"  N = {big}, {name}"] = Runner(envs, steer, True, whole_episode=whole)
    floor = PhysicsFloor(big)
    floor_one = PhysicsFloor(big, threads=1)
    runners[f"  N = {big}, physics only"] = floor
    runners[f"  N = {big}, physics only, 1 thread"] = floor_one
    try:
        ant = gym.make("Ant-v5")
    except Exception as e:  # gymnasium[mujoco] missing: say so, still report ours
        print(f"Ant-v5 unavailable ({type(e).__name__}: {e}); pip install 'gymnasium[mujoco]'")
    else:
        ant.action_space.seed(0)
        runners["Ant-v5"] = Runner(ant, lambda _o: ant.action_space.sample(), False)
    # Round robin in short bursts, so that a change of the machine's load hits all alike; Ant-v5
    # runs as long as any of ours does.
    burst = args.seconds / max(1, round(args.seconds / 0.5))
    ours = [r for name, r in runners.items() if name != "Ant-v5"]
    while any(r.needs_more(args.seconds) for r in ours):
        for name, runner in runners.items():
            if name == "Ant-v5" or runner.needs_more(args.seconds):
                runner.burst(burst)
    for runner in runners.values():
        if runner.env is not None:
            runner.env.close()
    theirs = runners["Ant-v5"].rate if "Ant-v5" in runners else None
    targets = {
        "Corridor-v0 (single)": 0.5,
        "Corridor-v0 batched N = 128": 6.0,
        "  N = 128, 1 thread": 3.5,
        "  N = 128, 3 faults, randomised": 4.0,
    }
    for name, runner in runners.items():
        ratio = "" if theirs is None else f"  {runner.rate / theirs:5.2f}x Ant-v5"
        target = f"  (target >= {targets[name]}x)" if name in targets else ""
        print(f"{name:<31}{runner.rate:9.0f} env-steps/s{ratio}{target}")
    print(
        "(a Corridor-v0 step is 40 ms simulated; the batched rows but loops average a whole "
        "episode of each env, its autoreset included: they ran "
        + ", ".join(
            f"{r.wall:.0f} s"
            for name, r in runners.items()
            if getattr(r, "whole_episode", False) and name != "Corridor-v0 (single)"
        )
        + ")"
    )
    print(
        f"(physics only: the plants of N = {big} replaying the batched env's physics, "
        f"{len(floor.ticks)} ticks, a whole episode of each env; ticks: {floor.share()})"
    )
    breakdown(max(sizes))
    reset_cost()


if __name__ == "__main__":
    import record  # its figures into docs/performance.md (make bench)

    record.run("envs", main, ("Corridor-v0", "Ant-v5"))
