"""Localisation that recovers: the group search, the growing covariance, the bounded turn, the
kidnap, and a property test over the schema's start, camera and landmark geometry.

A full group in the valid zone must give a fix: a run may stop for lost localisation only while
no group is fully in view (or for less than a second while one is). The property draws only
worlds the schema accepts (it refuses layouts whose beacon discs overlap).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from agvsim.cli import main
from agvsim.control.pid import IncrementalGains, IncrementalPid
from agvsim.errors import InputError
from agvsim.perception.geometry import Beacon, CameraMount, LandmarkMap
from agvsim.perception.lens import make_lens
from agvsim.perception.pose_filter import PoseEstimate, PoseFilter
from agvsim.perception.relocalise import GroupSearch
from agvsim.perception_setup import camera_mount
from agvsim.plant.sim import Simulation
from agvsim.scenario import COLOUR_NAMES, Scenario, landmark_layout, scenario_from_mapping
from agvsim.tools.runner import RunResult, run_scenario

# --- the search on its own ------------------------------------------------------------------------


def _map(spacing: float = 1.0, separation: float = 0.4, n: int = 8, z: float = 2.79) -> LandmarkMap:
    beacons = []
    for g in range(n):
        for k, dx in enumerate((-separation / 2, separation / 2)):
            xyz = np.array([1.0 + g * spacing + dx, 0.0, z])
            beacons.append(Beacon(id=len(beacons), group=g, colour=k, xyz=xyz))
    return LandmarkMap(tuple(beacons))


MOUNT = CameraMount(lens=make_lens("equidistant"), height_m=0.88, offset_xy_m=(0.1, 0.0))


def _detections(lm: LandmarkMap, pose: np.ndarray, zone_deg: float = 60.0):
    pix, theta = MOUNT.project(pose, lm.xyz())
    keep = np.flatnonzero(theta <= math.radians(zone_deg))
    return np.array([lm.beacons[i].colour for i in keep]), pix[keep], keep


def test_search_finds_the_group_nearest_the_prior_and_the_pose():
    lm = _map()
    truth = np.array([3.3, 0.12, math.radians(8.0)])
    colours, uv, ids = _detections(lm, truth)
    search = GroupSearch(lm, MOUNT, 0.4)
    # A prior 0.3 m and 10° off: the true groups are nearer than any shifted explanation.
    prior = truth + np.array([0.2, -0.22, math.radians(10.0)])
    found = search.search(colours, uv, prior, prior_std_m=0.01)
    assert found is not None
    assert set(found.beacon_ids) == set(ids.tolist())
    assert np.allclose(found.pose[:2], truth[:2], atol=1e-6)


def test_search_picks_the_wrong_group_past_half_the_spacing():
    # Identical groups: a prior more than half a spacing off along the path is explained better
    # by the neighbouring group. That is the physical limit the docstring states.
    lm = _map(spacing=1.0)
    truth = np.array([3.5, 0.0, 0.0])
    colours, uv, _ = _detections(lm, truth, zone_deg=30.0)
    search = GroupSearch(lm, MOUNT, 0.4)
    near = search.search(colours, uv, truth + np.array([0.45, 0.0, 0.0]), 0.01)
    far = search.search(colours, uv, truth + np.array([0.55, 0.0, 0.0]), 0.01)
    assert near is not None and far is not None
    assert abs(near.pose[0] - truth[0]) < 1e-6
    assert abs(far.pose[0] - (truth[0] + 1.0)) < 1e-6


def test_search_ignores_false_detections_and_needs_a_full_group():
    lm = _map()
    truth = np.array([2.0, 0.0, 0.0])
    colours, uv, ids = _detections(lm, truth)
    junk_uv = np.array([[200.0, 150.0], [500.0, 400.0], [300.0, 420.0]])
    colours2 = np.concatenate([colours, [0, 1, 0]])
    uv2 = np.concatenate([uv, junk_uv])
    search = GroupSearch(lm, MOUNT, 0.4)
    found = search.search(colours2, uv2, truth + np.array([0.1, 0.1, 0.05]), 0.01)
    assert found is not None and set(found.beacon_ids) == set(ids.tolist())
    # One beacon of each of two groups, too far apart to be a group: nothing to find.
    lone = [i for i in range(len(ids)) if lm.beacons[ids[i]].colour == 0][:1]
    lone += [i for i in range(len(ids)) if lm.beacons[ids[i]].colour == 1][-1:]
    assert search.search(colours[lone], uv[lone], truth, 0.01) is None


# --- the EKF and the controller -----------------------------------------------------------------


def _filter(**kw: Any) -> PoseFilter:
    start = PoseEstimate(np.zeros(3), np.diag([1e-6, 1e-6, 1e-6]), 0)
    return PoseFilter(start, effective_gauge_m=1.9, **kw)


def test_covariance_grows_with_time_standing_still():
    f = _filter()
    before = np.trace(f.estimate.cov[:2, :2])
    for _ in range(25):
        f.predict(0.0, 0.0, 0.04)
    grown = np.trace(f.estimate.cov[:2, :2]) - before
    assert grown == pytest.approx(2 * 0.01**2 * 1.0, rel=0.05)  # 0.01 m/√s for 1 s, x and y
    # Without the random walk (the filter before this change) the position hardly grew: a
    # prediction standing still stayed as certain as the last fix, and rejected every later one.
    still = _filter(random_walk_m=0.0, random_walk_rad=0.0)
    for _ in range(25):
        still.predict(0.0, 0.0, 0.04)
    assert np.trace(still.estimate.cov[:2, :2]) - before < 0.01 * grown


def test_a_hard_turn_is_less_certain_than_a_straight_run():
    straight, turning = _filter(), _filter()
    for _ in range(25):
        straight.predict(0.3, 0.3, 0.04)
        turning.predict(1.0, -0.4, 0.04)  # the same mean speed, the tracks skidding
    assert np.trace(turning.estimate.cov[:2, :2]) > 20 * np.trace(straight.estimate.cov[:2, :2])


def test_the_steer_limit_bounds_u_without_winding_up():
    gains = IncrementalGains.from_pid(0.5, 0.05, 0.0)
    pid = IncrementalPid(gains, k1=6.0, k2=10.0)
    for _ in range(50):
        assert pid.step(0.2, 0.3, 0.2) == pytest.approx(-0.2)  # the steer limit's room
    # Back on the path: out of the limit at once (no integral wound up behind it).
    assert abs(pid.step(0.0, 0.0, 0.2)) < 0.2


# --- the closed loop ------------------------------------------------------------------------------

# The reproduction: a lower ceiling, the camera lower on its mast, denser landmarks,
# 0.3 m/s, a start 0.2 m and 10° off the path. Before the fix it stopped for good after 0.9 s.
NEW_USER = {
    "name": "new_user",
    "seed": 1,
    "duration_s": 12.0,
    "mode": "automatic",
    "corridor": {"length_m": 24.0, "width_m": 2.4, "ceiling_height_m": 2.2},
    "landmarks": {"group_spacing_m": 1.0, "beacon_separation_m": 0.4},
    "camera": {"height_m": 0.6},
    "agv": {"start": {"x_m": 1.0, "y_m": 0.2, "yaw_deg": 10.0}},
    "control": {"base_speed_mps": 0.3},
}


def _new_user(**sections: Any) -> Scenario:
    return scenario_from_mapping({**NEW_USER, **sections}, "new_user")


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_the_new_user_scenario_keeps_its_fix(seed):
    r = run_scenario(_new_user(seed=seed), sensor="analytic").summary
    assert r["completed"], r["terminated_reason"]
    assert r["localisation_lost_stops"] == 0
    assert r["localisation_max_m"] < 0.03
    assert r["cross_track_rms_after_5s_m"] < 0.02


@pytest.mark.parametrize("noise", ["new", "old"])
def test_the_search_ends_a_lock_out_the_gate_alone_keeps(noise, monkeypatch):
    """A kidnap moves the estimate 0.3 m: the gate then rejects every correct fix, and with the
    search held off for 250 frames the AGV stays stopped; with the search (after 5 frames) it
    finds the groups again at once. Also with the old EKF noise (no slip, no random walk)."""
    if noise == "old":
        import agvsim.perception_setup as sensing

        settings_cls = sensing.PerceptionSettings

        def old_noise(**kw: Any):
            return settings_cls(**kw, slip_noise=0.0, random_walk_m=0.0, random_walk_rad=0.0)

        monkeypatch.setattr(sensing, "PerceptionSettings", old_noise)
    kidnap = [{"kind": "estimate_jump", "onset_s": 3.0, "duration_s": 1.0, "magnitude": 0.3}]
    runs = {}
    for after in (250, 5):
        perception = {**NEW_USER.get("perception", {}), "relocalise_after_frames": after}
        scenario = _new_user(faults=kidnap, perception=perception)
        runs[after] = run_scenario(scenario, sensor="analytic").summary
    held_off, searching = runs[250], runs[5]
    assert not held_off["completed"] and held_off["localisation_lost_stops"] == 1
    assert held_off["longest_without_fix_s"] > 5.0
    assert searching["completed"], searching["terminated_reason"]
    assert searching["relocalisations"] >= 1
    assert searching["longest_without_fix_s"] < 1.0


def test_a_kidnap_is_reported_in_summary_trajectory_and_rerun(tmp_path):
    fault = "faults=[{kind: estimate_jump, onset_s: 1.0, duration_s: 0.5, magnitude: 0.3}]"
    out = tmp_path / "run"
    args = ["run", "-", "--sensor", "analytic", "--rerun", "save", "--out", str(out)]
    scenario = tmp_path / "s.yaml"
    import yaml

    scenario.write_text(yaml.safe_dump({**NEW_USER, "duration_s": 2.0}), encoding="utf-8")
    args[1] = str(scenario)
    assert main([*args, "--set", fault]) == 0
    import csv
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["relocalisations"] == 1
    assert 0.0 < summary["longest_without_fix_s"] < 0.5
    assert summary["first_fix_s"] == 0.0
    assert summary["faults"][0]["relocalised_after_s"] <= 0.3
    with open(out / "trajectory.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    marked = [float(r["t"]) for r in rows if r["relocalised"] == "1"]
    assert len(marked) == 1 and 1.0 < marked[0] <= 1.3
    with open(out / "frames.csv", encoding="utf-8") as f:
        assert sum(r["relocalised"] == "1" for r in csv.DictReader(f)) == 1
    from rerun.chunk import RrdReader

    rows_per_entity: dict[str, int] = {}
    for chunk in RrdReader(out / "run.rrd").store().stream().to_chunks():
        path = str(chunk.entity_path)
        rows_per_entity[path] = rows_per_entity.get(path, 0) + chunk.num_rows
    assert rows_per_entity.get("/metrics/relocalisations") == 1


def test_estimate_jump_is_checked_by_field():
    with pytest.raises(InputError, match=r"faults\[0\]\.yaw_deg"):
        _new_user(faults=[{"kind": "lighting_dim", "onset_s": 1, "duration_s": 1, "yaw_deg": 5}])
    with pytest.raises(InputError, match=r"faults\[0\]\.magnitude"):
        _new_user(
            faults=[{"kind": "estimate_jump", "onset_s": 1, "duration_s": 1, "magnitude": 3.0}]
        )


# --- the property -------------------------------------------------------------------------------

# Runs may stop for lost localisation with a full group in view for at most this long.
GRACE_S = 1.0


def full_group_in_view(result: RunResult, scenario: Scenario, mount: CameraMount) -> np.ndarray:
    """Per tick, whether some group has both beacons inside the valid zone (ground truth)."""
    log = result.trajectory
    poses = np.column_stack([log.array("x"), log.array("y"), log.array("yaw")])
    layout = landmark_layout(scenario)
    xyz = np.array([b.world_xyz for b in layout])
    group = np.array([b.group for b in layout])
    zone = math.radians(scenario.perception.valid_zone_deg)
    out = np.zeros(len(poses), bool)
    for k, pose in enumerate(poses):
        _, theta = mount.project(pose, xyz)
        ok = np.nan_to_num(theta, nan=9.0) <= zone
        out[k] = any(ok[group == g].all() for g in np.unique(group))
    return out


def longest_lost_in_view(result: RunResult, in_view: np.ndarray, period: float) -> float:
    """The longest stretch stopped for lost localisation with a full group in view (s)."""
    status = result.trajectory.values("status")
    run = best = 0
    stopped = (s in ("localisation_lost", "waiting_for_fix") for s in status)
    for lost, seen in zip(stopped, in_view, strict=True):
        run = run + 1 if lost and seen else 0
        best = max(best, run)
    return best * period


@st.composite
def geometries(draw: st.DrawFn) -> dict[str, Any]:
    """A scenario over the schema's start, camera, ceiling, landmark and speed domain."""
    width = draw(st.floats(1.2, 4.0))
    ceiling = draw(st.floats(1.5, 10.0))
    camera = draw(st.floats(0.3, min(3.0, ceiling - 0.06)))
    spacing = draw(st.floats(0.3, 4.0))
    separation = draw(st.floats(0.05, 1.5))
    colours = draw(
        st.lists(st.sampled_from(sorted(COLOUR_NAMES)), min_size=2, max_size=2, unique=True)
    )
    free = width / 2.0 - 0.31
    return {
        "name": "property",
        "seed": draw(st.integers(0, 2**16)),
        "duration_s": 10.0,
        "mode": "automatic",
        "corridor": {"length_m": 16.0, "width_m": width, "ceiling_height_m": ceiling},
        "landmarks": {
            "group_spacing_m": spacing,
            "beacon_separation_m": separation,
            "first_group_m": draw(st.floats(0.0, 2.0)),
            "colours": [{"name": c} for c in colours],
        },
        "camera": {"height_m": camera},
        "agv": {
            "start": {
                "x_m": draw(st.floats(1.0, 3.0)),
                "y_m": draw(st.floats(-free, free)),
                "yaw_deg": draw(st.floats(-30.0, 30.0)),
            }
        },
        "control": {"base_speed_mps": draw(st.floats(0.1, 1.2))},
        # The start the AGV believes is off by up to a third of the group spacing.
        "randomisation": {"start_offset_m": draw(st.floats(0.0, min(0.3, spacing / 3.0)))},
    }


def _lost_in_view_s(data: dict[str, Any], sensor: str) -> tuple[float, str | None]:
    """Runs a drawn geometry: the longest time stopped with a full group in view, and why."""
    try:
        scenario = scenario_from_mapping(data, "property.yaml")  # checks consistency too
    except InputError:
        scenario = None  # outside the schema's domain: not an example
    assume(scenario is not None)
    result = run_scenario(scenario, sensor=sensor)
    mount = camera_mount(scenario, Simulation(scenario, np.random.default_rng(0)).model)
    in_view = full_group_in_view(result, scenario, mount)
    lost = longest_lost_in_view(result, in_view, scenario.timing.control_period_s)
    return lost, result.summary["terminated_reason"]


PROPERTY = settings(
    deadline=None,
    derandomize=True,
    database=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


@pytest.mark.spread  # the fast tier's longest test: started first, beside the rest
@settings(PROPERTY, max_examples=60)
@given(data=geometries())
def test_no_lock_out_with_a_full_group_in_view_analytic(data):
    lost, why = _lost_in_view_s(data, "analytic")
    assert lost <= GRACE_S, why


@pytest.mark.slow
@settings(PROPERTY, max_examples=8)
@given(data=geometries())
def test_no_lock_out_with_a_full_group_in_view_rendered(data):
    lost, why = _lost_in_view_s(data, "rendered")
    assert lost <= GRACE_S, why


# --- beacons that cannot both be there ------------------------------------------------------------

# The rendered property test once drew this run, stopped 9 s with a full group in view: the
# separation equals the spacing, so each group's cyan disc lies exactly on the next group's blue.
COINCIDENT = {
    "name": "coincident",
    "seed": 0,
    "duration_s": 10.0,
    "mode": "automatic",
    "corridor": {"length_m": 16.0, "width_m": 2.0, "ceiling_height_m": 2.0},
    "landmarks": {
        "group_spacing_m": 1.0,
        "beacon_separation_m": 1.0,
        "first_group_m": 1.0,
        "colours": [{"name": "blue"}, {"name": "cyan"}],
    },
    "camera": {"height_m": 1.0},
    "agv": {"start": {"x_m": 1.0, "y_m": 0.0, "yaw_deg": 0.0}},
    "control": {"base_speed_mps": 1.0},
}


def test_coincident_discs_are_refused():
    """Two solid discs cannot share the ceiling: the camera would see one disc where the map
    has two, so no group at all. The schema refuses the layout, naming the separation."""
    with pytest.raises(InputError) as e:
        scenario_from_mapping(COINCIDENT, "coincident.yaml")
    assert e.value.field == "landmarks.beacon_separation_m"
    assert "beacons 1 and 2 (groups 0 and 1) are 0 m apart" in str(e.value)


@pytest.mark.slow
@pytest.mark.parametrize("separation", [0.86, 1.14])
def test_the_same_corridor_with_the_discs_apart_keeps_its_fix_rendered(separation):
    # 0.14 m between a group's cyan and the next group's blue (2 cm edge to edge), before it
    # (0.86) or past it (1.14, the groups interleave): blue beside cyan, every pair at 1 m or
    # so, and still one fix after another.
    landmarks = {**COINCIDENT["landmarks"], "beacon_separation_m": separation}
    scenario = scenario_from_mapping({**COINCIDENT, "landmarks": landmarks}, "apart")
    r = run_scenario(scenario, sensor="rendered").summary
    assert r["completed"], r["terminated_reason"]
    assert r["localisation_lost_stops"] == 0
    assert r["relocalisations"] == 0
    assert r["longest_without_fix_s"] < 0.1
    assert r["localisation_max_m"] < 0.02
