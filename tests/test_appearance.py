"""The corridor's appearance (agvsim.plant.appearance, docs/appearance.md): the section's parsing,
the generated textures, the fittings, the sun, the pedestrians (protective stop, occlusion in the
image and in the analytic sensor's rays), the camera response and the appearance's randomisation.
The plain look's frames are checked byte for byte elsewhere (tests/test_zone.py's frame rendered
before the zone mode existed, and every rendered test)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from agvsim import constants as names
from agvsim.plant import appearance, camera_response, clutter, textures
from agvsim.plant.camera import Camera
from agvsim.plant.detector import TargetProjector, camera_pose
from agvsim.plant.randomisation import draw_world
from agvsim.plant.sim import Simulation
from agvsim.plant.world import build_model
from agvsim.scenario import Scenario, camera_lens, load_scenario, scenario_from_mapping
from agvsim.scenario.appearance_sections import AppearanceConfig, CameraResponseConfig, Person
from agvsim.tools.runner import run_scenario

from .conftest import SCENARIOS, assert_bad_input, write_yaml

REALISTIC = SCENARIOS / "paper_corridor_realistic_look.yaml"
MANUAL = {"mode": "manual", "manual": {"schedule": [{"t_s": 0, "left_mps": 0.0, "right_mps": 0.0}]}}


# --- the section ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("appearance_section", "field", "reason"),
    [
        ({"lights": {"tpye": "panel"}}, "appearance.lights.tpye", "unknown key"),
        ({"lights": {"spacing_m": 0.1}}, "appearance.lights.spacing_m", "expected a number ≥"),
        ({"lights": {"type": "chandelier"}}, "appearance.lights.type", "panel"),
        ({"daylight": {"time_of_day_h": 25}}, "appearance.daylight.time_of_day_h", "number ≤"),
        ({"people": [{"path_m": [[1, 0]]}]}, "appearance.people[0].path_m", "at least 2"),
        ({"people": [{"path_m": [[1, 0], [1, 0]]}]}, "appearance.people.0.path_m", "same point"),
        (
            {"camera_response": {"gain_range": [2.0, 1.0]}},
            "appearance.camera_response.gain_range",
            "lo > hi",
        ),
        ({"materials": {"ceiling": "marble"}}, "appearance.materials.ceiling", "tiles"),
    ],
)
def test_bad_appearance_is_named(appearance_section, field, reason, tmp_path, capsys):
    path = write_yaml(tmp_path / "bad.yaml", {**MANUAL, "appearance": appearance_section})
    assert_bad_input(["validate", str(path)], capsys, "bad.yaml", field, reason)


def test_plain_look_adds_nothing():
    plain, _ = build_model(Scenario())
    assert not Scenario().appearance.active
    assert (plain.ngeom, plain.nlight, plain.ntex, plain.nmat, plain.nbody) == (
        build_model(scenario_from_mapping({"appearance": {}}, "t"))[0].ngeom,
        2,
        1,
        plain.nmat,
        plain.nbody,
    )
    assert not any(plain.geom(i).name.startswith(names.FITTING_PREFIX) for i in range(plain.ngeom))


def test_realistic_scenario_builds_every_part():
    sc = load_scenario(REALISTIC)
    model, info = build_model(sc)
    geoms = [model.geom(i).name for i in range(model.ngeom)]
    fittings = [g for g in geoms if g.startswith(names.FITTING_PREFIX)]
    assert len(fittings) == len(appearance.fitting_positions(sc)) >= 10
    assert model.light(names.DAYLIGHT).id >= 0
    assert sum(g.startswith("clutter_") for g in geoms) >= 8
    assert sum(g.startswith(names.PERSON_PREFIX) for g in geoms) == 2 * len(sc.appearance.people)
    assert model.ntex == 1 + 3  # the plain floor's checker, and ceiling, walls, floor
    # No fitting comes near a beacon disc.
    r = sc.landmarks.disc_diameter_m / 2.0 + appearance.FITTING_BEACON_CLEARANCE_M
    along, across = appearance.fitting_size(sc)
    for x, y in appearance.fitting_positions(sc):
        for b in info.beacons:
            dx = max(abs(b.world_xyz[0] - x) - along / 2.0, 0.0)
            dy = max(abs(b.world_xyz[1] - y) - across / 2.0, 0.0)
            assert math.hypot(dx, dy) >= r - 1e-9


# --- generation -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "make",
    [
        textures.tile_texture,
        textures.plaster_texture,
        textures.terrazzo_texture,
        textures.linoleum_texture,
    ],
)
def test_textures_are_seeded(make):
    a = make(np.random.default_rng(1), (0.8, 0.8, 0.8))
    b = make(np.random.default_rng(1), (0.8, 0.8, 0.8))
    c = make(np.random.default_rng(2), (0.8, 0.8, 0.8))
    assert a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3
    assert a.tobytes() == b.tobytes()
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 1.0
    assert a.std() > 1.0  # a pattern, not a flat colour


def test_ceiling_tiles_have_a_darker_grid():
    tex = textures.tile_texture(np.random.default_rng(0), (0.8, 0.8, 0.8), tiles=4, px=64)
    grey = tex.mean(axis=2)
    assert grey[:, 64].mean() < 0.85 * grey[:, 32].mean()
    assert grey[0, :].mean() < 0.85 * grey[32, :].mean()


def test_sun_follows_the_time_of_day():
    def sun_at(h, side="left"):
        sc = scenario_from_mapping(
            {
                "appearance": {
                    "daylight": {
                        "enabled": True,
                        "time_of_day_h": h,
                        "window_side": side,
                        "max_elevation_deg": 50,
                    }
                }
            },
            "t",
        )
        return appearance.sun(sc)

    noon = sun_at(12.0)
    assert math.degrees(noon.elevation_rad) == pytest.approx(50.0)
    assert noon.level == pytest.approx(1.0)
    assert noon.direction[1] < 0 < sun_at(12.0, "right").direction[1]  # in through the window
    assert noon.direction[2] < 0  # downwards
    assert sun_at(20.0).level == 0.0  # night
    assert 0.0 < sun_at(8.0).level < sun_at(10.0).level < 1.0
    assert sun_at(8.0).direction[0] * sun_at(16.0).direction[0] < 0  # it crosses the corridor


def test_clutter_is_seeded_and_keeps_off_the_wall_objects():
    sc = load_scenario(REALISTIC)
    items = clutter.clutter_items(sc)
    again = clutter.clutter_items(sc)
    other = clutter.clutter_items(
        sc.model_copy(
            update={
                "appearance": sc.appearance.model_copy(
                    update={"clutter": sc.appearance.clutter.model_copy(update={"seed": 99})}
                )
            }
        )
    )
    assert items == again and items != other
    assert {it.kind for it in items} == {"door", "notice_board", "poster", "sign"}
    for it in items:
        if it.kind == "poster":
            continue
        for obj in sc.corridor.interference:
            if obj.side == it.side:
                assert abs(obj.x_m - it.x_m) >= (obj.width_m + it.width_m) / 2.0 or (
                    it.bottom_m >= obj.bottom_m + obj.height_m
                    or obj.bottom_m >= it.bottom_m + it.height_m
                )


# --- pedestrians ----------------------------------------------------------------------------------


def test_a_pedestrian_walks_their_schedule():
    sc = scenario_from_mapping(
        {
            **MANUAL,
            "appearance": {
                "people": [
                    {"path_m": [[2, 1], [2, -1], [4, -1]], "start_s": 1.0, "speed_mps": 1.0},
                    {"path_m": [[5, 0], [6, 0]], "stay": True},
                ]
            },
        },
        "t",
    )
    sim = Simulation(sc, np.random.default_rng(0))
    people = appearance.People(sc.appearance.people, sim.model)
    assert people.position(0, 0.5) is None
    assert people.position(0, 2.0) == pytest.approx((2.0, 0.0))
    assert people.position(0, 4.0) == pytest.approx((3.0, -1.0))
    assert people.position(0, 6.0) is None  # gone
    assert people.position(1, 99.0) == pytest.approx((5.0 + 1.0, 0.0))  # stays
    body = sim.model.body(names.person(0)).id
    assert sim.data.xpos[body][2] < -10  # parked at the start
    for _ in range(50):  # to t = 2 s
        sim.step(0.0, 0.0)
    assert sim.data.xpos[body] == pytest.approx((2.0, 0.0, 0.0), abs=0.03)


def _crossing(sensor: str = "analytic", **extra):
    """An AGV on the paper corridor's path; a person crosses it at x = 7 m (under the landmark
    group there) while the AGV comes up to them."""
    data = {
        "name": "person_crossing",
        "seed": 3,
        "duration_s": 32.0,
        "corridor": {"length_m": 14.0},
        "landmarks": {"first_group_m": 1.0, "group_spacing_m": 2.0, "beacon_separation_m": 0.4},
        "agv": {"start": {"x_m": 1.0, "y_m": 0.0, "yaw_deg": 0.0}},
        "control": {"protective_stop_distance_m": 0.5},
        "appearance": {
            "people": [
                {"path_m": [[7.0, 1.15], [7.0, -1.15]], "start_s": 7.0, "speed_mps": 0.35},
            ]
        },
        **extra,
    }
    return run_scenario(scenario_from_mapping(data, "t"), sensor=sensor)


def test_a_person_crossing_makes_the_agv_stop_and_it_resumes():
    result = _crossing()
    s = result.summary
    assert s["completed"] and s["end_reason"] == "goal_reached", s["terminated_reason"]
    assert s["protective_stops"] >= 1
    t, speed = result.trajectory.array("t"), result.trajectory.array("speed_mps")
    status = np.array(result.trajectory.values("status"))
    stopped = (status == "protective_stop") & (speed < 0.01)
    assert stopped.sum() > 10
    t_stop = t[stopped]
    assert 7.0 < t_stop.min() and t_stop.max() < 7.0 + 2.3 / 0.35 + 1.0  # while they crossed
    assert np.max(speed[t > t_stop.max() + 2.0]) > 0.5  # and drove on at speed
    x = result.trajectory.array("x")
    assert x[stopped].max() < 7.0 - 0.2 - 0.36  # short of the person: never touched them
    # Where it waited, the person crossing hides beacons in the valid zone from the lens (so
    # the rendered run of the slow tier has a tracker to ride it out).
    assert _hidden_in_zone(float(x[stopped].mean())) >= {8, 9}


def _hidden_in_zone(x_m: float) -> set[int]:
    """Beacons in the valid zone the crossing person hides (analytic rays) from an AGV standing
    at ``x_m`` while they cross."""
    sc = scenario_from_mapping(
        {
            **MANUAL,
            "corridor": {"length_m": 14.0},
            "landmarks": {"first_group_m": 1.0, "group_spacing_m": 2.0, "beacon_separation_m": 0.4},
            "agv": {"start": {"x_m": x_m, "y_m": 0.0, "yaw_deg": 0.0}},
            "appearance": {"people": [{"path_m": [[7.0, 1.15], [7.0, -1.15]], "speed_mps": 0.35}]},
        },
        "t",
    )
    sim = Simulation(sc, np.random.default_rng(0))
    c, lens = sc.corridor, camera_lens(sc.camera)
    box = ((0.0, -c.width_m / 2.0, 0.0), (c.length_m, c.width_m / 2.0, c.ceiling_height_m))
    proj = TargetProjector(sim.model, lens, sim.info.beacons, box)
    hidden: set[int] = set()
    for _ in range(170):  # the crossing: 2.3 m at 0.35 m/s
        sim.step(0.0, 0.0)
        rot, origin = camera_pose(sim.data, sim.model.camera(names.CAMERA).id)
        uv, ok = proj.project(sim.data, rot, origin)
        theta = lens.radius_to_theta(np.hypot(uv[:, 0] - lens.cx, uv[:, 1] - lens.cy))
        zone = np.nan_to_num(theta, nan=9.0) <= math.radians(sc.perception.valid_zone_deg)
        hidden |= set(np.flatnonzero(zone & ~ok).tolist())
    return hidden


@pytest.fixture(scope="module")
def occluded():
    """A person standing 0.75 m ahead of the lens, on the line of sight to the beacon 2 m ahead
    (their head crosses it), and the same world without them."""
    base = {
        **MANUAL,
        "landmarks": {"first_group_m": 3.2, "group_spacing_m": 4.0, "beacon_separation_m": 0.4},
    }
    person = {"path_m": [[1.75, 0.0], [1.76, 0.0]], "stay": True, "speed_mps": 3.0}
    worlds = {}
    for key, people in (("person", [person]), ("none", [])):
        sc = scenario_from_mapping({**base, "appearance": {"people": people}}, "t")
        sim = Simulation(sc, np.random.default_rng(0))
        sim.step(0.0, 0.0)
        worlds[key] = sim
    return worlds


def test_a_person_hides_a_beacon_from_the_analytic_sensor(occluded):
    hidden = {}
    for key, sim in occluded.items():
        c = sim.scenario.corridor
        box = ((0.0, -c.width_m / 2.0, 0.0), (c.length_m, c.width_m / 2.0, c.ceiling_height_m))
        proj = TargetProjector(sim.model, camera_lens(sim.scenario.camera), sim.info.beacons, box)
        rot, origin = camera_pose(sim.data, sim.model.camera(names.CAMERA).id)
        _, ok = proj.project(sim.data, rot, origin)
        hidden[key] = ok
    assert hidden["none"][0] and not hidden["person"][0]  # beacon 0 at x = 3 m
    assert (hidden["person"] <= hidden["none"]).all()  # a person hides, never reveals


def test_a_person_hides_a_beacon_in_the_image(occluded):
    masks = {}
    for key, sim in occluded.items():
        with Camera(
            sim.model, sim.info.beacons, sim.scenario.camera, np.random.default_rng(0)
        ) as cam:
            masks[key] = cam.landmark_mask(sim.data)
            image = cam.capture(sim.data).image
        if key == "person":
            # The person is in the image: the pixels around the head are not the ceiling.
            assert image.reshape(-1, 3).std(axis=0).max() > 10
    assert (masks["none"] == 0).sum() > 20
    assert (masks["person"] == 0).sum() == 0
    seen = masks["person"] >= 0
    assert (masks["person"][seen] == masks["none"][seen]).all()  # what is seen is where it was


# --- camera response ------------------------------------------------------------------------------


def test_auto_exposure_converges_slowly_to_its_target():
    cfg = CameraResponseConfig(
        auto_exposure=True, target_mean=0.5, time_constant_s=0.8, gain_range=[0.2, 5.0]
    )
    inside = np.ones((40, 40), bool)
    response = camera_response.CameraResponse(cfg, 0.04, inside)
    dark = np.full((40, 40, 3), 64, np.uint8)
    gains = []
    for _ in range(150):
        out = response.apply(dark, None)
        gains.append(response.gain)
    assert gains[0] < 1.2  # slow: a frame moves it by little
    assert gains[25] < gains[100]  # still rising after a second
    assert out.mean() / 255.0 == pytest.approx(0.5, abs=0.02)
    bright = np.full((40, 40, 3), 250, np.uint8)
    for _ in range(200):
        out = response.apply(bright, None)
    assert response.gain == pytest.approx(0.51, abs=0.03)


def test_bloom_spreads_a_bright_source_and_is_off_by_default():
    assert not CameraResponseConfig().active and not AppearanceConfig().active
    image = np.full((80, 80, 3), 100, np.uint8)
    image[35:45, 35:45] = 255
    out = camera_response.CameraResponse(
        CameraResponseConfig(bloom=True), 0.04, np.ones((80, 80), bool)
    ).apply(image, None)
    assert out[40, 48].mean() > 120  # a halo next to the source
    assert out[5, 5].mean() == pytest.approx(100, abs=2)  # far away: unchanged
    assert (out[35:45, 35:45] == 255).all()


def test_person_defaults():
    p = Person(path_m=[[0, 0], [1, 0]])
    assert p.speed_mps > 0 and not p.stay


# --- randomisation --------------------------------------------------------------------------------


def _randomised_frame(seed: int) -> np.ndarray:
    sc = load_scenario(REALISTIC, ["randomisation.appearance=true"])
    world = draw_world(sc, 24, np.random.default_rng(seed)).scenario
    sim = Simulation(world, np.random.default_rng(0))
    zone = math.radians(world.perception.valid_zone_deg)
    with Camera(
        sim.model,
        sim.info.beacons,
        world.camera,
        np.random.default_rng(0),
        zone_rad=zone,
        appearance=world.appearance,
    ) as cam:
        return cam.capture(sim.data).image


def test_appearance_randomisation_is_seeded_and_varies():
    a, b, c = _randomised_frame(1), _randomised_frame(1), _randomised_frame(2)
    assert a.tobytes() == b.tobytes()
    inside = a.max(axis=2) > 0
    stats = [(img[inside].mean(axis=0), img[inside].std(axis=0)) for img in (a, c)]
    assert np.abs(stats[0][0] - stats[1][0]).max() > 3.0 or (
        np.abs(stats[0][1] - stats[1][1]).max() > 3.0
    )
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 5.0


def test_appearance_draw_changes_the_look_only():
    sc = load_scenario(REALISTIC, ["randomisation.appearance=true"])
    plain = load_scenario(REALISTIC)
    a = draw_world(sc, 24, np.random.default_rng(5))
    b = draw_world(plain, 24, np.random.default_rng(5))
    assert a.scenario.appearance != plain.appearance
    assert a.scenario.appearance.people == plain.appearance.people
    back = {"appearance": plain.appearance, "randomisation": plain.randomisation}
    assert a.scenario.model_copy(update=back) == b.scenario  # the other draws as they were


# --- the realistic look in the closed loop (rendered: slow) --------------------------------------


@pytest.mark.slow
def test_realistic_look_paper_corridor_meets_the_bars():
    result = run_scenario(load_scenario(REALISTIC), sensor="rendered")
    s = result.summary
    assert s["completed"], s["terminated_reason"]
    assert s["cross_track_rms_after_5s_m"] <= 0.03
    assert s["cross_track_max_after_5s_m"] <= 0.05
    assert s["protective_stops"] >= 1  # the pedestrian crossing at x = 17 m


@pytest.mark.slow
def test_a_person_crossing_under_beacons_is_ridden_out_by_the_tracker():
    result = _crossing("rendered")
    s = result.summary
    assert s["completed"] and s["end_reason"] == "goal_reached", s["terminated_reason"]
    assert s["protective_stops"] >= 1
    assert s["longest_without_fix_s"] < 0.5
    status = set(result.trajectory.values("status"))
    assert "localisation_lost" not in status
    assert s["cross_track_max_after_5s_m"] <= 0.05


def test_the_fisheye_camera_draws_the_nearest_fittings_only():
    sc = load_scenario(REALISTIC, ["appearance.lights.sources_rendered=3"])
    model, _ = build_model(sc)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    picker = camera_response.LightPicker(model, sc.appearance)
    cam = np.array([9.1, 0.0, 0.88])
    picker.select(model, data, cam)
    active = set(np.flatnonzero(model.light_active).tolist())
    fittings = [i for i in range(model.nlight) if model.light(i).name.startswith("ceiling_light_")]
    nearest = sorted(fittings, key=lambda i: np.linalg.norm(data.light_xpos[i] - cam))[:3]
    assert active == {0, model.light(names.DAYLIGHT).id, *nearest}
    picker.restore(model)
    assert model.light_active.all()  # every light again for the other views


def test_summary_names_the_drawn_look():
    sc = load_scenario(REALISTIC, ["randomisation.appearance=true", "duration_s=1"])
    drawn = run_scenario(sc, sensor="analytic").summary["randomisation"]
    assert drawn["appearance_texture_seed"] != sc.appearance.materials.texture_seed
    assert "appearance_clutter_seed" in drawn


def test_a_person_setting_out_from_the_agvs_start_is_refused(tmp_path, capsys):
    # Found by the fuzz: they collided before the first tick (a run of 0 s).
    data = {"appearance": {"people": [{"path_m": [[0.45, 0.0], [0.0, 0.0]], "radius_m": 0.38}]}}
    path = write_yaml(tmp_path / "bad.yaml", data)
    assert_bad_input(["validate", str(path)], capsys, "bad.yaml", "appearance.people.0.path_m")
    # The same walk setting out later, once the AGV has left, is fine.
    from agvsim.cli import main

    data["appearance"]["people"][0]["start_s"] = 5.0
    assert main(["validate", str(write_yaml(tmp_path / "later.yaml", data))]) == 0


def test_a_short_wide_person_builds():
    # Found by the fuzz: at 0.5 m tall the body's capsule had no length ("fromto points too
    # close" from MuJoCo's compiler, a traceback).
    sc = Scenario.model_validate(
        {
            "mode": "manual",
            "appearance": {"people": [{"path_m": [[5.0, 0.0], [5.0, 1.0]], "height_m": 0.5}]},
        }
    )
    model, _ = build_model(sc)
    body = model.geom(names.person(0, "body")).id
    assert model.geom_size[body, 1] > 0.0  # a capsule of some length
