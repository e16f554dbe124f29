"""RL baseline (extra ``rl``): PPO from stable-baselines3 on the analytic ``AgvSim/Corridor-v0``.

    python -m agvsim.tools.rl train --algo ppo --timesteps 150000 --envs 2 --out runs/rl
    python -m agvsim.tools.rl evaluate --model runs/rl/ppo_corridor.zip --seeds 5 --out runs/rl

``evaluate`` runs the trained policy and the incremental PID on the same scenarios and seeds
(from the same start: no start jitter) and writes ``comparison.csv`` and ``comparison.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agvsim.errors import InputError

# The corridor it was trained on, and a corner it never saw (the PID turns on the spot there;
# the policy has no speed control by default).
EVAL_SCENARIOS = ("paper_corridor", "l_turn")


def _sb3():
    try:
        import stable_baselines3
    except ImportError:
        raise InputError(
            "agvsim.tools.rl",
            "stable-baselines3",
            "needs the 'rl' extra: pip install torch==2.13.0 'agvsim[rl]'",
        ) from None
    return stable_baselines3


def _scenario_path(name: str) -> Path:
    from agvsim.envs.corridor import DEFAULT_SCENARIO

    path = Path(name)
    return path if path.suffix in (".yaml", ".yml") else DEFAULT_SCENARIO.parent / f"{name}.yaml"


def train(
    out: Path,
    *,
    timesteps: int,
    seed: int = 0,
    envs: int = 1,
    scenario: str = "paper_corridor",
    overrides: list[str] | None = None,
    progress: bool | None = None,
    batched: bool = False,
) -> dict[str, Any]:
    """Trains PPO and saves ``ppo_corridor.zip``, ``train.json`` and ``progress.csv``.

    ``progress.csv`` is SB3's training log.

    ``progress``: a bar of the steps trained on stderr (None: only on a terminal).
    ``batched``: the ``envs`` envs as one batched ``Corridor-v0`` in this process
    (:func:`batched_vec_env`) instead of one env per process.
    """
    sb3 = _sb3()
    import gymnasium as gym
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    import agvsim  # noqa: F401

    # A small MLP: one torch thread leaves the cores to the simulation workers.
    torch.set_num_threads(1)
    path = str(_scenario_path(scenario))
    out.mkdir(parents=True, exist_ok=True)
    kwargs = {"scenario": path, "overrides": list(overrides or [])}
    if batched:
        vec = batched_vec_env(envs, seed, **kwargs)
    else:
        vec = make_vec_env(
            lambda: gym.make("agvsim:AgvSim/Corridor-v0", **kwargs),
            n_envs=envs,
            seed=seed,
            vec_env_cls=SubprocVecEnv if envs > 1 else DummyVecEnv,
            vec_env_kwargs={"start_method": "spawn"} if envs > 1 else None,
        )
    model = sb3.PPO(
        "MlpPolicy",
        vec,
        seed=seed,
        n_steps=1024 // envs if envs > 1 else 1024,
        batch_size=256,
        learning_rate=3e-4,
        gamma=0.99,
        verbose=0,
    )
    # The training curve goes to out/progress.csv (left alone, SB3 makes a /tmp/SB3-* folder
    # for every run).
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(out), ["csv"]))
    t0 = time.perf_counter()
    show = sys.stderr.isatty() if progress is None else progress
    model.learn(total_timesteps=timesteps, callback=_progress_callback(sb3, timesteps, show))
    wall = time.perf_counter() - t0
    model.save(out / "ppo_corridor.zip")
    vec.close()
    info = {
        "algo": "ppo",
        "timesteps": timesteps,
        "envs": envs,
        "batched": batched,
        "seed": seed,
        "scenario": path,
        "overrides": list(overrides or []),
        "wall_time_s": wall,
        "stable_baselines3": sb3.__version__,
    }
    (out / "train.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def batched_vec_env(n: int, seed: int | None = None, **kwargs: Any) -> Any:
    """The batched ``Corridor-v0``, in one process, as a stable-baselines3 ``VecEnv``.

    The env is :class:`agvsim.envs.vector.CorridorVectorEnv`; ``VecMonitor`` keeps the episode
    statistics.

    SB3 resets an env in the step that ends it and hands the last observation over in
    ``info["terminal_observation"]``; this adapter does so (``CorridorVectorEnv.reset_env``), so
    it steps exactly as ``make_vec_env`` of ``Corridor-v0`` seeded alike (tests/test_rl.py).

    Args:
        n: envs in the batch.
        seed: env i is seeded ``seed + i`` at the first reset (as ``make_vec_env``).
        kwargs: ``CorridorVectorEnv``'s arguments (``scenario``, ``overrides``, ...).
    """
    _sb3()
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecEnv, VecMonitor

    import agvsim  # noqa: F401  (registers the ids)

    class BatchedCorridor(VecEnv):
        def __init__(self) -> None:
            self.batch = gym.make_vec(
                "AgvSim/Corridor-v0",
                num_envs=n,
                vectorization_mode="vector_entry_point",
                **kwargs,
            )
            batch = self.batch
            super().__init__(n, batch.single_observation_space, batch.single_action_space)
            if seed is not None:
                self.seed(seed)
            self._actions = np.zeros(batch.action_space.shape, np.float32)

        def reset(self) -> np.ndarray:
            seeds = None if all(s is None for s in self._seeds) else self._seeds
            obs, _ = self.batch.reset(seed=seeds)
            self._reset_seeds()
            self._reset_options()
            return obs

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = actions

        def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict]]:
            obs, reward, terminated, truncated, _ = self.batch.step(self._actions)
            done = terminated | truncated
            infos: list[dict[str, Any]] = [{} for _ in range(n)]
            for i, info in enumerate(infos):
                info["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                if done[i]:
                    info["terminal_observation"] = obs[i].copy()
                    obs[i] = self.batch.reset_env(i)
            return obs, reward.astype(np.float32), done, infos

        def close(self) -> None:
            self.batch.close()

        def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
            return [getattr(self.batch, attr_name) for _ in self._get_indices(indices)]

        def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
            setattr(self.batch, attr_name, value)

        def env_method(self, method_name: str, *args: Any, indices: Any = None, **kw: Any):
            raise NotImplementedError("the batched Corridor-v0 has no per-env methods")

        def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
            return [False for _ in self._get_indices(indices)]

    return VecMonitor(BatchedCorridor())


def _progress_callback(sb3: Any, timesteps: int, show: bool) -> Any:
    """An SB3 callback driving a tqdm bar (SB3's own needs ``rich``, which we do not ship)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class Progress(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=timesteps, unit="step", desc="PPO", disable=not show)

        def _on_step(self) -> bool:
            self.bar.n = min(self.num_timesteps, timesteps)
            self.bar.refresh()
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return Progress()


def _metrics(times: np.ndarray, cross: np.ndarray, completed: bool) -> dict[str, Any]:
    from agvsim.metrics import CrossTrack

    m = CrossTrack.of(times, cross)
    return {
        "completed": completed,
        "cross_track_rms_m": m.rms_m,
        "cross_track_rms_after_5s_m": math.nan if m.rms_after_m is None else m.rms_after_m,
        "cross_track_max_after_5s_m": math.nan if m.max_after_m is None else m.max_after_m,
        "final_cross_track_m": m.final_m,
        "sim_time_s": float(times[-1]),
    }


def _run_policy(model: Any, path: str, seed: int, overrides: list[str]) -> dict[str, Any]:
    import gymnasium as gym

    import agvsim  # noqa: F401
    from agvsim.scenario import load_scenario

    # The time limit of the scenario as run (its duration_s, overrides included), as for the PID;
    # the env's reset already takes the first tick.
    sc = load_scenario(path, overrides)
    steps = max(1, math.floor(sc.duration_s / sc.timing.control_period_s + 1e-9) - 1)
    env = gym.make(
        "AgvSim/Corridor-v0",
        scenario=path,
        overrides=overrides,
        randomisation={},
        max_episode_steps=steps,
    )
    try:
        obs, info = env.reset(seed=seed)
        times, cross = [info["t_s"]], [info["cross_track_m"]]
        done, reason = False, None
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            times.append(info["t_s"])
            cross.append(info["cross_track_m"])
            done, reason = terminated or truncated, info["terminated_reason"]
    finally:
        env.close()
    return _metrics(np.array(times), np.array(cross), reason in (None, "goal"))


def _run_pids(path: str, seeds: int, overrides: list[str]) -> list[dict[str, Any]]:
    """The PID's runs of seeds 0 .. seeds-1 (one batch of single runs): their metrics."""
    from agvsim.scenario import load_scenario
    from agvsim.tools.runner import run_scenarios

    scenarios = [load_scenario(path, [*overrides, f"seed={seed}"]) for seed in range(seeds)]
    out = []
    for result in run_scenarios(scenarios, sensor="analytic"):
        log = result.trajectory
        times, cross = log.array("t"), log.array("cross_track_m")
        out.append(_metrics(times, cross, bool(result.summary["completed"])))
    return out


def evaluate(
    model_path: Path,
    out: Path,
    *,
    seeds: int = 3,
    scenarios: tuple[str, ...] = EVAL_SCENARIOS,
    overrides: list[str] | None = None,
) -> list[dict[str, Any]]:
    """PPO and the PID on the same scenarios and seeds; writes comparison.csv and .md."""
    sb3 = _sb3()
    model = sb3.PPO.load(model_path)
    rows = []
    for name in scenarios:
        path = str(_scenario_path(name))
        pids = _run_pids(path, seeds, list(overrides or []))
        for seed, pid in enumerate(pids):
            ppo = _run_policy(model, path, seed, list(overrides or []))
            rows.append({"scenario": name, "seed": seed, "controller": "ppo", **ppo})
            rows.append({"scenario": name, "seed": seed, "controller": "pid", **pid})
    out.mkdir(parents=True, exist_ok=True)
    keys = list(rows[0])
    with open(out / "comparison.csv", "w", encoding="utf-8") as f:
        f.write(",".join(keys) + "\n")
        for r in rows:
            f.write(",".join(str(r[k]) for k in keys) + "\n")
    (out / "comparison.md").write_text(comparison_table(rows), encoding="utf-8")
    return rows


def comparison_table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per scenario and controller, means over seeds."""
    lines = [
        "| scenario | controller | completed | cross-track RMS | RMS after 5 s "
        "| max after 5 s | final offset |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(r["scenario"] for r in rows):
        for ctrl in ("pid", "ppo"):
            sel = [r for r in rows if r["scenario"] == name and r["controller"] == ctrl]
            if not sel:
                continue

            def cm(key: str, rs: list = sel) -> str:
                return f"{np.mean([abs(r[key]) for r in rs]) * 100:.1f} cm"

            done = sum(r["completed"] for r in sel)
            lines.append(
                f"| {name} | {ctrl.upper()} | {done}/{len(sel)} | {cm('cross_track_rms_m')} "
                f"| {cm('cross_track_rms_after_5s_m')} | {cm('cross_track_max_after_5s_m')} "
                f"| {cm('final_cross_track_m')} |"
            )
    return "\n".join(lines) + "\n"


def _verdicts(rows: list[dict[str, Any]]) -> list[str]:
    out = []
    for name in dict.fromkeys(r["scenario"] for r in rows):

        def worst(ctrl: str, name: str = name) -> float:
            sel = [r for r in rows if r["scenario"] == name and r["controller"] == ctrl]
            return 100 * float(np.mean([r["cross_track_max_after_5s_m"] for r in sel]))

        out.append(
            f"- {name}: after the first 5 s PPO strays up to {worst('ppo'):.1f} cm from the "
            f"path on average, the PID {worst('pid'):.1f} cm."
        )
    return out


def write_report(path: Path, model: Path, rows: list[dict[str, Any]], seeds: int) -> None:
    """The baseline report: training budget, exact commands, the comparison table."""
    train_info = json.loads((model.parent / "train.json").read_text())
    hours = train_info["timesteps"] * 0.04 / 3600
    budget = (
        f"{train_info['timesteps']:,} environment steps ({hours:.1f} "
        f"simulated hours) on {train_info['envs']} worker(s), seed {train_info['seed']}, "
        f"{train_info['wall_time_s'] / 60:.0f} min of wall time on a 2-core CPU machine; "
        f"stable-baselines3 {train_info['stable_baselines3']}"
    )
    text = [
        "# RL baseline: PPO against the incremental PID",
        "",
        "PPO (stable-baselines3, `MlpPolicy`, default hyper-parameters but `n_steps` 1024 in all "
        "and batch 256) learns the steering u of `AgvSim/Corridor-v0` with the analytic sensor on "
        "`scenarios/paper_corridor.yaml` (the AGV starts 0.3 m and 5° off the path, with a "
        "±5 cm / ±2° start jitter in training). Its observation is the AGV's own estimate "
        "(heading and cross-track error, encoder speed, curvature ahead, fix flag); the reward "
        "is about +1 per tick for progress at the nominal speed, minus min(|r|/0.5 m, 1), minus "
        "0.2 min(|θ|/0.5, 1), minus 0.05 (Δa)², and −50 for hitting a wall. The PID is the "
        "scenario's incremental PID (K1 = 6, K2 = 10). Both run the same scenarios and seeds "
        "from the same start.",
        "",
        f"Training budget: {budget}.",
        "",
        "```sh",
        f"python -m agvsim.tools.rl train --algo ppo --timesteps {train_info['timesteps']} "
        f"--envs {train_info['envs']} --seed {train_info['seed']} --out runs/rl",
        f"python -m agvsim.tools.rl evaluate --model runs/rl/ppo_corridor.zip --seeds {seeds} "
        "--out runs/rl --doc docs/rl_baseline.md",
        "```",
        "",
        f"Means over {seeds} seeds (cross-track errors against ground truth; for an episode "
        "that did not complete, up to where it ended):",
        "",
        comparison_table(rows),
        *_verdicts(rows),
        "",
        "The policy was trained on the straight paper corridor only and cannot change its speed "
        "(`control_speed` is off): a corner is outside what it learnt, where the PID slows down "
        "and turns on the spot.",
        "",
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(text), encoding="utf-8")


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m agvsim.tools.rl``."""
    fmt = argparse.ArgumentDefaultsHelpFormatter
    parser = argparse.ArgumentParser(
        prog="python -m agvsim.tools.rl", description=__doc__.splitlines()[0], formatter_class=fmt
    )
    sub = parser.add_subparsers(dest="command", required=True)
    tr = sub.add_parser("train", help="train PPO on the analytic Corridor-v0", formatter_class=fmt)
    tr.add_argument("--algo", choices=("ppo",), default="ppo", help="the learning algorithm")
    tr.add_argument("--timesteps", type=int, default=150_000, help="env steps to train for")
    tr.add_argument(
        "--envs", type=int, default=1, help="parallel envs (more than 1: spawned processes)"
    )
    tr.add_argument(
        "--batched",
        action="store_true",
        help="the envs as one batched Corridor-v0 in this process, not one process each",
    )
    tr.add_argument("--seed", type=int, default=0, help="seed of the policy and the envs")
    tr.add_argument(
        "--scenario", default="paper_corridor", help="a shipped scenario's name or a YAML file"
    )
    override = {
        "dest": "overrides",
        "action": "append",
        "default": [],
        "metavar": "KEY.PATH=VALUE",
        "help": "override a scenario field (repeatable)",
    }
    tr.add_argument("--set", **override)
    tr.add_argument("--out", required=True, help="directory for ppo_corridor.zip and train.json")
    ev = sub.add_parser(
        "evaluate", help="PPO against the PID on the same scenarios and seeds", formatter_class=fmt
    )
    ev.add_argument("--model", required=True, help="the trained ppo_corridor.zip")
    ev.add_argument("--seeds", type=int, default=3, help="seeds per scenario, for both")
    ev.add_argument(
        "--scenario",
        action="append",
        help="scenario to compare on (repeatable); default: " + ", ".join(EVAL_SCENARIOS),
    )
    ev.add_argument("--set", **override)
    ev.add_argument("--out", required=True, help="directory for the comparison's results")
    ev.add_argument("--doc", help="also write a Markdown report (e.g. docs/rl_baseline.md)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``python -m agvsim.tools.rl train|evaluate``."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            info = train(
                Path(args.out),
                timesteps=args.timesteps,
                seed=args.seed,
                envs=args.envs,
                scenario=args.scenario,
                overrides=args.overrides,
                batched=args.batched,
            )
            print(f"trained {info['timesteps']} steps in {info['wall_time_s']:.0f} s -> {args.out}")
        else:
            rows = evaluate(
                Path(args.model),
                Path(args.out),
                seeds=args.seeds,
                scenarios=tuple(args.scenario or EVAL_SCENARIOS),
                overrides=args.overrides,
            )
            print(comparison_table(rows))
            if args.doc:
                write_report(Path(args.doc), Path(args.model), rows, args.seeds)
    except InputError as e:
        print(f"agvsim.tools.rl: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
