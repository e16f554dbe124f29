"""A batch is a set of single runs: run i of a batch is the single run of its scenario and seed.

Bit for bit: the trajectory's and the frames' cells as written, and ``summary.json`` less the
wall-clock fields (:data:`tests.golden.WALL_CLOCK`), for every analytic world the batch may meet:
every fault kind, an obstacle and the protective stop, pedestrians and clutter, the analytic
sensor's noise, misses and false detections, every randomisation field, the reality gap (survey
error and frame-time jitter among its sources), both fusion modes and both timing profiles.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from agvsim.records import ColumnLog, RunResult
from agvsim.run_batch import RunBatch
from agvsim.scenario import Scenario, load_scenario
from agvsim.scenario.base import FAULT_SPECS
from agvsim.tools.runner import run_batch, run_scenario, run_scenarios

from .golden import ROOT, WALL_CLOCK


def _every_fault() -> str:
    """Every fault kind once, one after the other over 8 s (beacon 5 for those that need one)."""
    items = []
    for k, (kind, spec) in enumerate(FAULT_SPECS.items()):
        beacon = ", beacon_id: 5" if spec.needs_beacon else ""
        items.append(f"{{kind: {kind}{beacon}, onset_s: {1.0 + 0.6 * k:g}, duration_s: 1.5}}")
    return f"faults=[{', '.join(items)}]"


_RANDOMISATION = (
    "randomisation={light_scale: [0.7, 1.3], beacon_rgb_tolerance: 0.05, "
    "camera_noise_std: [0, 4], focal_scale: [0.98, 1.02], center_offset_px: 3, "
    "start_offset_m: 0.1, start_yaw_deg: 3, appearance: true}"
)

# name: (scenario file, --set overrides); each short.
CASES: dict[str, tuple[str, list[str]]] = {
    "faults": ("robustness.yaml", [_every_fault(), "duration_s=8"]),
    "obstacle_stop": ("obstacle_stop.yaml", ["duration_s=14"]),
    "people_clutter": ("paper_corridor_realistic_look.yaml", ["duration_s=5"]),
    "noisy_sensor": (
        "paper_corridor.yaml",
        [
            "duration_s=4",
            "camera.effects.noise_std=3",
            "perception.analytic.miss_probability=0.1",
            "perception.analytic.false_positives_per_frame=0.7",
        ],
    ),
    "randomised": ("paper_corridor.yaml", ["duration_s=4", _RANDOMISATION]),
    "reality_gap": ("paper_realistic.yaml", ["duration_s=4"]),
    "no_fusion": ("paper_corridor.yaml", ["duration_s=4", "perception.fusion=none"]),
    "reference_profile": ("paper_corridor.yaml", ["duration_s=3", "timing.profile=reference"]),
    "l_turn": ("l_turn.yaml", ["duration_s=8"]),
}


def _scenario(name: str, seed: int) -> Scenario:
    path, overrides = CASES[name]
    return load_scenario(ROOT / "scenarios" / path, [*overrides, f"seed={seed}"])


def _cells(log: ColumnLog) -> list[tuple[str, ...]]:
    from agvsim.records import _cell

    return [tuple(_cell(v) for v in row) for row in log.rows()]


def _same_run(batched: RunResult | Exception, single: RunResult) -> None:
    assert isinstance(batched, RunResult), batched
    assert _cells(batched.trajectory) == _cells(single.trajectory)
    assert _cells(batched.frames) == _cells(single.frames)
    assert _summary(batched) == _summary(single)


def _summary(result: RunResult) -> str:
    """The summary less its wall-clock fields, as JSON (NaN equal to NaN)."""
    kept = {k: v for k, v in result.summary.items() if k not in WALL_CLOCK}
    return json.dumps(kept, sort_keys=True)


def _check(scenarios: list[Scenario], threads: int = 2) -> list[RunResult | Exception]:
    batched = run_batch(scenarios, sensor="analytic", threads=threads)
    assert len(batched) == len(scenarios)
    for scenario, result in zip(scenarios, batched, strict=True):
        _same_run(result, run_scenario(scenario, sensor="analytic"))
    return batched


def test_one_batch_of_every_world_is_their_single_runs() -> None:
    # One run of each world in one batch: worlds of different geometry each get their own
    # physics batch; the runs end at different ticks (the obstacle's stop, the L's turn).
    scenarios = [_scenario(name, 7) for name in CASES]
    batched = _check(scenarios)
    assert {r.summary["timing_profile"] for r in batched if isinstance(r, RunResult)} == {
        "fast",
        "reference",
    }
    assert len({len(r.trajectory) for r in batched if isinstance(r, RunResult)}) > 1


@pytest.mark.slow  # every world, three seeds in a batch of its own, ~2 min
@pytest.mark.parametrize("name", sorted(CASES))
def test_every_world_batches_bit_for_bit(name: str) -> None:
    _check([_scenario(name, seed) for seed in (3, 4, 5)], threads=2)


def test_a_batch_of_seeds_on_one_thread_is_the_single_runs() -> None:
    _check([_scenario("noisy_sensor", seed) for seed in (1, 2)], threads=1)


def test_runs_of_one_world_share_a_physics_batch() -> None:
    from agvsim.loop import Loop

    def loop(name: str, seed: int) -> Loop:
        return Loop(_scenario(name, seed), "analytic", np.random.default_rng(seed))

    loops = [loop("noisy_sensor", 1), loop("no_fusion", 2), loop("obstacle_stop", 1)]
    try:
        batch = RunBatch(loops, threads=1)
        assert batch.worlds == 2  # the obstacle is compiled into its world
        batch.close()
    finally:
        for lp in loops:
            lp.close()


def test_a_failing_run_is_its_own_result_and_the_others_go_on(monkeypatch) -> None:
    import agvsim.loop

    real = agvsim.loop.Loop.decide

    def crash_for_seed_2(self, *args):
        if self.scenario.seed == 2 and self.ticks == 5:
            raise RuntimeError("simulated crash")
        return real(self, *args)

    # Loop.begin's last part (a batch calls the three parts of each run in turn).
    monkeypatch.setattr(agvsim.loop.Loop, "decide", crash_for_seed_2)
    scenarios = [_scenario("noisy_sensor", seed) for seed in (1, 2, 3)]
    results = run_batch(scenarios, sensor="analytic", threads=1)
    assert isinstance(results[1], RuntimeError) and "simulated crash" in str(results[1])
    monkeypatch.undo()
    for i in (0, 2):
        _same_run(results[i], run_scenario(scenarios[i], sensor="analytic"))
    with pytest.raises(RuntimeError):
        monkeypatch.setattr(agvsim.loop.Loop, "decide", crash_for_seed_2)
        run_scenarios(scenarios, sensor="analytic", threads=1)


def test_a_singular_fix_fails_its_run_only(monkeypatch) -> None:
    # The compiled fix of the trusted rows is one call for the batch's runs; a row whose fix
    # meets a singular innovation covariance fails that run (as the single run raises), and the
    # other rows of the call go on as their single runs.
    from agvsim.perception import frame_rows

    real = frame_rows.TrackRows.run
    calls: list[int] = []

    def singular_once(self, *args) -> None:
        real(self, *args)
        calls.append(len(self.info))
        if len(calls) >= 20 and len(self.info) == 3 and not any(c < 0 for c in calls):
            self.info[1, 0] = frame_rows.SINGULAR  # the middle run's row
            calls.append(-1)

    monkeypatch.setattr(frame_rows.TrackRows, "run", singular_once)
    scenarios = [_scenario("noisy_sensor", seed) for seed in (1, 2, 3)]
    results = run_batch(scenarios, sensor="analytic", threads=1)
    assert -1 in calls
    assert isinstance(results[1], np.linalg.LinAlgError), results[1]
    monkeypatch.undo()
    for i in (0, 2):
        _same_run(results[i], run_scenario(scenarios[i], sensor="analytic"))


def test_batch_wall_times_add_up_to_shares() -> None:
    results = run_scenarios([_scenario("no_fusion", s) for s in (1, 2)], threads=1)
    for r in results:
        assert r.summary["wall_time_s"] > 0
        assert r.summary["real_time_factor"] == pytest.approx(
            r.summary["sim_time_s"] / r.summary["wall_time_s"]
        )
