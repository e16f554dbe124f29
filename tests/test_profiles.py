"""Physics profiles (agvsim.timing): auto's resolution; reference is today's; fast is faithful."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim import timing
from agvsim.loop import Loop
from agvsim.plant.sim import Simulation
from agvsim.scenario import load_scenario
from agvsim.timing import FAST, REFERENCE, resolve_profile
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS, assert_bad_input, manual_scenario, write_yaml


def _open_floor(profile: str, **timing) -> object:
    """A manual scenario with room to turn for half a minute."""
    return manual_scenario(
        [(0.0, 0.0, 0.0)],
        timing={"profile": profile, **timing},
        corridor={"length_m": 100.0, "width_m": 40.0},
        agv={"start": {"x_m": 50.0}},
    )


def _yaw_rate(profile: str, command: tuple[float, float], seconds: float = 26.0) -> float:
    """Mean yaw rate from 2 s to ``seconds`` under a fixed command (rad/s)."""
    sim = Simulation(_open_floor(profile), np.random.default_rng(0))
    yaws = []
    for _ in range(round(seconds / 0.04)):
        sim.step(*command)
        yaws.append(sim.state().yaw_rad)
    yaws = np.unwrap(yaws)
    return float((yaws[-1] - yaws[49]) / ((len(yaws) - 50) * 0.04))


# --- resolution ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "sensor, expected", [("analytic", "fast"), (None, "fast"), ("rendered", "reference")]
)
def test_auto_resolves_by_sensor(sensor, expected):
    sc = manual_scenario([(0.0, 0.0, 0.0)])
    assert sc.timing.profile == "auto" and sc.timing.physics_step_s is None
    resolved = resolve_profile(sc, sensor)
    assert resolved.timing.profile == expected
    assert resolved.timing.physics_step_s == {"fast": 0.008, "reference": 0.002}[expected]
    assert resolve_profile(resolved, sensor) is resolved  # concrete stays as it is
    if sensor != "rendered":  # (no renderer for this)
        loop = Loop(sc, sensor, np.random.default_rng(0))
        assert loop.scenario.timing == loop.plant.sim.scenario.timing == resolved.timing
        loop.close()


def test_auto_falls_back_to_reference_where_fast_does_not_fit():
    # A 42 ms control period: a whole number of 2 ms steps, not of 8 ms ones.
    sc = manual_scenario([(0.0, 0.0, 0.0)], timing={"control_period_s": 0.042})
    assert resolve_profile(sc, "analytic").timing.profile == "reference"
    # An explicit step pins the physics: auto keeps it, in the reference profile.
    pinned = manual_scenario([(0.0, 0.0, 0.0)], timing={"physics_step_s": 0.004})
    assert resolve_profile(pinned, "analytic").timing.model_dump() == {
        **pinned.timing.model_dump(),
        "profile": "reference",
    }


def test_explicit_fast_that_does_not_fit_is_bad_input(tmp_path, capsys):
    path = write_yaml(
        tmp_path / "bad.yaml",
        {"name": "bad", "mode": "manual", "timing": {"profile": "fast", "control_period_s": 0.042}},
    )
    assert_bad_input(["validate", str(path)], capsys, str(path), "timing.profile", "8 ms")


def test_explicit_step_overrides_the_profiles():
    sc = resolve_profile(
        manual_scenario([(0.0, 0.0, 0.0)], timing={"profile": "fast", "physics_step_s": 0.008}),
        None,
    )
    sim = Simulation(sc, np.random.default_rng(0))
    assert sim.model.opt.timestep == 0.008 and sim.steps_per_control == 5
    assert sim.drive_steps_per_physics == 4  # the drive still runs at 2 ms


# --- what each profile does ---------------------------------------------------------------------


def test_reference_is_todays_physics_bit_for_bit():
    """Sensors on the last step only and the camera refresh leave the physics as it was."""
    sim = Simulation(_open_floor("reference"), np.random.default_rng(0))
    m, d = sim.model, mujoco.MjData(sim.model)
    mujoco.mj_forward(m, d)
    drive = Simulation(_open_floor("reference"), np.random.default_rng(0)).drive
    left = [m.geom(g).id for g in names.TRACK_LEFT_PADS]
    right = [m.geom(g).id for g in names.TRACK_RIGHT_PADS]
    commands = [(0.6, 0.6), (0.3, 0.8), (-0.4, 0.4), (0.0, 0.0)]
    for k in range(200):
        command = commands[(k // 50) % len(commands)]
        sim.step(*command)
        for _ in range(20):  # as the simulator stepped before profiles: every step, sensors on
            v_left, v_right = drive.step(*command)
            m.geom_surfacevel[left, 0], m.geom_surfacevel[right, 0] = -v_left, -v_right
            mujoco.mj_step(m, d)
    assert np.array_equal(sim.data.qpos, d.qpos)
    assert np.array_equal(sim.data.qvel, d.qvel)
    assert np.array_equal(sim.data.sensordata, d.sensordata)


@pytest.mark.parametrize("profile", ["reference", "fast"])
def test_camera_pose_matches_qpos_after_a_tick(profile):
    sim = Simulation(_open_floor(profile), np.random.default_rng(0))
    for _ in range(30):
        sim.step(0.5, 0.7)
    fresh = mujoco.MjData(sim.model)
    fresh.qpos[:], fresh.qvel[:], fresh.mocap_pos[:] = (
        sim.data.qpos,
        sim.data.qvel,
        sim.data.mocap_pos,
    )
    mujoco.mj_forward(sim.model, fresh)
    assert np.array_equal(sim.data.cam_xpos, fresh.cam_xpos)
    assert np.array_equal(sim.data.cam_xmat, fresh.cam_xmat)
    assert np.array_equal(sim.data.geom_xpos, fresh.geom_xpos)


def test_fast_takes_the_fine_step_in_sharp_turns_only():
    """8 ms steps, 4 ms in a tick whose track speeds differ by more than 0.3 m/s (timing.FAST)."""
    sim = Simulation(_open_floor("fast"), np.random.default_rng(0))
    assert sim.model.opt.impratio == FAST.impratio == 2.0
    steps = []
    for command in [(0.6, 0.6)] * 20 + [(-0.25, 0.25)] * 25 + [(0.6, 0.6)] * 20:
        t0 = sim.time_s
        sim.step(*command)
        steps.append(sim.model.opt.timestep)
        assert sim.time_s - t0 == pytest.approx(0.04, abs=1e-12)
    # The drive's lag (1.5 m/s² at most) parts the tracks by 0.3 m/s a few ticks into the spot
    # turn, and brings them within it again a few ticks into the straight run.
    assert steps[:21] == [0.008] * 21
    assert set(steps[35:45]) == {0.004}
    assert steps[-10:] == [0.008] * 10
    # An explicit step other than the profile's is kept in every tick.
    pinned = resolve_profile(
        manual_scenario([(0.0, 0.0, 0.0)], timing={"profile": "fast", "physics_step_s": 0.004}),
        None,
    )
    sim = Simulation(pinned, np.random.default_rng(0))
    for _ in range(5):
        sim.step(-0.25, 0.25)
        assert sim.model.opt.timestep == 0.004


def test_a_reset_after_a_sharp_turn_starts_on_the_coarse_step():
    sc = _open_floor("fast")
    sim = Simulation(sc, np.random.default_rng(0))
    for _ in range(5):
        sim.step(-0.4, 0.4)
    assert sim.model.opt.timestep == 0.004
    assert sim.reset(sc, np.random.default_rng(1))
    fresh = Simulation(sc, np.random.default_rng(1))
    assert sim.model.opt.timestep == fresh.model.opt.timestep == 0.008
    for _ in range(20):
        sim.step(-0.4, 0.4)
        fresh.step(-0.4, 0.4)
    assert np.array_equal(sim.data.qpos, fresh.data.qpos)


def test_track_speeds_are_the_exact_lag_in_both_profiles():
    sims = [Simulation(_open_floor(p), np.random.default_rng(0)) for p in ("reference", "fast")]
    for k in range(40):
        command = (0.6, 0.2) if k < 20 else (-0.3, 0.5)
        states = []
        for sim in sims:
            sim.step(*command)
            states.append(sim.state())
        assert states[0].track_left_mps == states[1].track_left_mps
        assert states[0].track_right_mps == states[1].track_right_mps
        assert states[0].t_s == pytest.approx(states[1].t_s, abs=1e-12)


def test_fast_is_deterministic():
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml", ["duration_s=4"])
    runs = [run_scenario(sc, sensor="analytic") for _ in range(2)]
    assert runs[0].trajectory == runs[1].trajectory and runs[0].frames == runs[1].frames


# --- fast is faithful to reference --------------------------------------------------------------


@pytest.mark.parametrize(
    "command", [(-0.25, 0.25), (0.55, 0.65), (0.6, 0.3)], ids=["spot_turn", "gentle_arc", "arc"]
)
def test_fast_turns_as_fast_as_reference(command):
    ref, fast = _yaw_rate("reference", command), _yaw_rate("fast", command)
    assert abs(ref) > 0.1
    assert fast == pytest.approx(ref, rel=0.05)


def test_paper_corridor_meets_its_bar_on_fast():
    sc = load_scenario(SCENARIOS / "paper_corridor.yaml")
    assert resolve_profile(sc, "analytic").timing.profile == "fast"
    s = run_scenario(sc, sensor="analytic").summary
    assert s["completed"] and s["end_reason"] == "goal_reached"
    assert s["cross_track_rms_after_5s_m"] <= 0.03
    assert s["cross_track_max_after_5s_m"] <= 0.05
    assert s["localisation_rms_m"] <= 0.02
    assert s["mujoco_warnings"] == {}


# --- the fast profile's skipped stages ----------------------------------------------------------


def _contact_cases(profile: str = "fast") -> dict[str, object]:
    """Worlds that exercise every contact: the hull against an obstacle and a wall, the mast."""
    box = {"position_m": [2.5, 0.1], "size_m": [0.4, 0.4, 0.5]}
    timing = {"profile": profile}
    return {
        "obstacle": manual_scenario([(0.0, 0.6, 0.6)], timing=timing, obstacles=[box]),
        "wall": manual_scenario([(0.0, 0.6, 0.6)], timing=timing, corridor={"length_m": 4.0}),
        "realistic": load_scenario(
            SCENARIOS / "paper_realistic.yaml", [f"timing.profile={profile}"]
        ),
    }


@pytest.mark.parametrize("case", ["obstacle", "wall", "realistic"])
@pytest.mark.parametrize("base", [FAST, REFERENCE], ids=["fast", "reference"])
def test_the_skipped_stages_change_no_result(base, case, monkeypatch):
    """A profile's ``disable`` (stages no world uses) leaves every step as it was, bit for bit."""
    assert base.disable
    commands = [(0.6, 0.6)] * 100 + [(-0.4, 0.4)] * 30 + [(0.3, 0.8)] * 30 + [(0.6, 0.6)] * 40
    runs = []
    for profile in (base, dataclasses.replace(base, disable=())):
        monkeypatch.setitem(timing.PROFILES, base.name, profile)
        sim = Simulation(_contact_cases(base.name)[case], np.random.default_rng(0))
        run = []
        for command in commands:
            sim.step(*command)
            run.append(
                (sim.data.qpos.copy(), sim.data.qvel.copy(), sim.data.sensordata.copy())
                + (sim.data.ncon, sim.blocking_contact())
            )
        runs.append((run, sim.model.opt.disableflags, sim.warnings()))
    (with_flags, flags, warnings), (without, plain, _) = runs
    assert flags != plain and warnings == {}
    assert case == "realistic" or any(tick[4] for tick in with_flags)  # the hull touched
    for a, b in zip(with_flags, without, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3], strict=True))
        assert a[3:] == b[3:]


def test_fine_options_hold_in_fine_ticks_only(monkeypatch):
    """A profile's ``fine_options`` (benchmarks/bench_contact_settings.py tries them)."""
    pyramidal = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)
    profile = dataclasses.replace(FAST, fine_options=(("cone", pyramidal), ("impratio", 3.0)))
    monkeypatch.setitem(timing.PROFILES, "fast", profile)
    sc = _open_floor("fast")
    sim = Simulation(sc, np.random.default_rng(0))
    elliptic = int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    seen = set()
    for command in [(0.6, 0.6)] * 5 + [(-0.4, 0.4)] * 10:
        sim.step(*command)
        fine = sim.model.opt.timestep == FAST.fine_step_s
        expected = (pyramidal, 3.0) if fine else (elliptic, FAST.impratio)
        assert (sim.model.opt.cone, sim.model.opt.impratio) == expected
        seen.add(fine)
    assert seen == {True, False}
    assert sim.reset(sc, np.random.default_rng(0))  # starts on the coarse step's options
    assert (sim.model.opt.cone, sim.model.opt.impratio) == (elliptic, FAST.impratio)


def test_a_world_that_uses_a_skipped_stage_is_refused():
    from agvsim.plant.world import _check_skipped_stages

    limited = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint type="hinge" range="-1 1"/><geom size="0.1"/></body>'
        "</worldbody></mujoco>"
    )
    _check_skipped_stages(limited, ("mjDSBL_EQUALITY", "mjDSBL_ISLAND"))  # not used: fine
    with pytest.raises(RuntimeError, match="mjDSBL_LIMIT"):
        _check_skipped_stages(limited, FAST.disable)
