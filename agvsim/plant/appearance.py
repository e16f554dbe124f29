"""The corridor's appearance: textures, ceiling lights, daylight, clutter, people, camera response.

Everything here is driven by the scenario's ``appearance:`` section
(:class:`agvsim.scenario.appearance_sections.AppearanceConfig`) and is off by default: with the
section at its defaults :func:`build_into` adds nothing, the fish-eye renderer draws with its one
light as before and no image is post-processed, so the plain look is byte-identical.

- :func:`build_into` adds the look to the world's ``MjSpec``: procedurally generated textures
  (numpy, from ``materials.texture_seed``; no files), the light fittings (emissive geoms flush
  with the ceiling, each with a point light under it), the sunlight (a directional light from
  the time of day), the clutter on the walls and the pedestrians (mocap bodies).
- :class:`People` puts the pedestrians where their schedule has them, once per control tick,
  as the simulation does with obstacles: they collide with the AGV, the range sensors see them,
  and the camera and the occlusion rays see them (they are mocap bodies:
  :class:`agvsim.plant.detector.TargetProjector` boxes them as moving occluders).
- :mod:`agvsim.plant.camera_response`: which light sources the fish-eye camera draws per frame, and
  the camera's answer to light (auto-exposure, blooming).
- :mod:`agvsim.plant.textures`: the generated textures; :mod:`agvsim.plant.clutter`: the doors,
  boards and signs on the walls.
- :func:`draw_appearance` draws a look per run from the run's generator (the
  ``randomisation.appearance`` switch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.plant.clutter import clutter_into
from agvsim.plant.textures import linoleum_texture, plaster_texture, terrazzo_texture, tile_texture
from agvsim.scenario import Scenario, landmark_layout
from agvsim.scenario.appearance_sections import AppearanceConfig, Person

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_CAPSULE = mujoco.mjtGeom.mjGEOM_CAPSULE
_SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
_RGB = int(mujoco.mjtTextureRole.mjTEXROLE_RGB)
# As agvsim.plant.world: visual-only parts, and parts the AGV collides with (bit 2).
_VISUAL_ONLY = {"contype": 0, "conaffinity": 0}
_ENVIRONMENT = {"contype": 0, "conaffinity": 2}
# Bodies not in the corridor are parked here, far below the floor (as agvsim.plant.world's
# obstacles).
PARKING_Z_M = -50.0
# A fitting's face sits this far below the ceiling: above the beacons' faces (1 cm below it), so
# a fitting never hides a beacon, and far enough from the ceiling's face not to z-fight.
FITTING_DEPTH_M = 0.004
# Fittings are left out where they would come nearer than this to a beacon disc's edge.
FITTING_BEACON_CLEARANCE_M = 0.1
# The plain colours (models/common/materials.xml), used where a colour is left null.
PLAIN_CEILING_RGB = (0.86, 0.86, 0.84)
PLAIN_WALL_RGB = (0.80, 0.80, 0.76)
FLOOR_RGB = (0.55, 0.52, 0.47)


# --- building the look into the world -------------------------------------------------------------


def _texture(spec: mujoco.MjSpec, name: str, image: np.ndarray, cube: bool = False) -> None:
    w = image.shape[1]
    if cube:  # the same image on the six faces: a box then shows it on its sides too
        image = np.concatenate([image] * 6)
    kind = mujoco.mjtTexture.mjTEXTURE_CUBE if cube else mujoco.mjtTexture.mjTEXTURE_2D
    tex = spec.add_texture(name=name, type=kind, width=w, height=image.shape[0], nchannel=3)
    tex.data = image.tobytes()


def _textured(
    spec: mujoco.MjSpec, material: str, texture: str, repeat_per_m: float, box: bool = True
) -> None:
    mat = spec.material(material)
    mat.textures[_RGB] = texture
    # Measured in the rendered image: with texuniform, a box face repeats a 2-D texture
    # ``texrepeat`` times per 2 m (its coordinates run over the half extents), a plane per 1 m.
    k = 2.0 if box else 1.0
    mat.texrepeat = [k * repeat_per_m, k * repeat_per_m]
    mat.texuniform = True
    mat.rgba = [1.0, 1.0, 1.0, 1.0]


def _materials(spec: mujoco.MjSpec, cfg: AppearanceConfig) -> None:
    m = cfg.materials
    rng = np.random.default_rng(m.texture_seed)
    ceiling_rgb = m.ceiling_rgb or PLAIN_CEILING_RGB
    wall_rgb = m.wall_rgb or PLAIN_WALL_RGB
    floor_rgb = m.floor_rgb or FLOOR_RGB
    # One child generator per surface: choosing another floor leaves the ceiling's pattern.
    r_ceiling, r_wall, r_floor = rng.spawn(3)
    if m.ceiling == "tiles":
        _texture(spec, "appearance_ceiling", tile_texture(r_ceiling, ceiling_rgb))
        _textured(spec, "ceiling", "appearance_ceiling", 1.0 / (4 * m.tile_size_m))
    elif m.ceiling == "plaster":
        _texture(spec, "appearance_ceiling", plaster_texture(r_ceiling, ceiling_rgb))
        _textured(spec, "ceiling", "appearance_ceiling", 1.0 / 2.0)
    elif m.ceiling_rgb is not None:
        spec.material("ceiling").rgba = [*m.ceiling_rgb, 1.0]
    if m.walls == "plaster":
        _texture(spec, "appearance_wall", plaster_texture(r_wall, wall_rgb), cube=True)
        _textured(spec, "wall", "appearance_wall", 1.0 / 2.0)
    elif m.wall_rgb is not None:
        spec.material("wall").rgba = [*m.wall_rgb, 1.0]
    floor = {"terrazzo": terrazzo_texture, "linoleum": linoleum_texture}.get(m.floor)
    if floor is not None:
        _texture(spec, "appearance_floor", floor(r_floor, floor_rgb))
        _textured(spec, "floor", "appearance_floor", 1.0 / 2.0, box=False)
    elif m.floor_rgb is not None:
        spec.material("floor").rgba = [*m.floor_rgb, 1.0]
    mat = spec.material("floor")
    mat.specular = m.floor_specular
    mat.shininess = 0.5 if m.floor_specular > 0 else mat.shininess


def fitting_positions(scenario: Scenario) -> list[tuple[float, float]]:
    """(x, y) of each ceiling light fitting, every ``spacing_m`` along the corridor.

    Fittings that would come within :data:`FITTING_BEACON_CLEARANCE_M` of a beacon disc are left
    out.
    """
    lights = scenario.appearance.lights
    if not lights.active:
        return []
    along, across = fitting_size(scenario)
    half_w = scenario.corridor.width_m / 2.0
    beacons = np.array([b.world_xyz[:2] for b in landmark_layout(scenario)]).reshape(-1, 2)
    r = scenario.landmarks.disc_diameter_m / 2.0 + FITTING_BEACON_CLEARANCE_M
    y = lights.lateral_offset_m
    if abs(y) + across / 2.0 > half_w:
        return []
    out = []
    x = lights.first_m
    while x + along / 2.0 <= scenario.corridor.length_m:
        if x - along / 2.0 >= 0.0:
            # Distance from each beacon centre to the fitting's rectangle.
            dx = np.maximum(np.abs(beacons[:, 0] - x) - along / 2.0, 0.0)
            dy = np.maximum(np.abs(beacons[:, 1] - y) - across / 2.0, 0.0)
            if not len(beacons) or np.hypot(dx, dy).min() >= r:
                out.append((float(x), float(y)))
        x += lights.spacing_m
    return out


def fitting_size(scenario: Scenario) -> tuple[float, float]:
    """(along x, across) extent of a fitting, m."""
    lights = scenario.appearance.lights
    if lights.size_m is not None:
        return float(lights.size_m[0]), float(lights.size_m[1])
    return (0.6, 0.6) if lights.type == "panel" else (1.2, 0.08)


def _lights(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    lights = scenario.appearance.lights
    h = scenario.corridor.ceiling_height_m
    along, across = fitting_size(scenario)
    mat = spec.add_material(name="ceiling_light")
    mat.rgba = [*lights.rgb, 1.0]
    mat.emission = lights.emission
    mat.specular = 0.0
    diffuse = [lights.source_diffuse * c for c in lights.rgb]
    for i, (x, y) in enumerate(fitting_positions(scenario)):
        spec.worldbody.add_geom(
            name=names.fitting(i),
            type=_BOX,
            pos=[x, y, h - FITTING_DEPTH_M / 2.0],
            size=[along / 2.0, across / 2.0, FITTING_DEPTH_M / 2.0],
            material="ceiling_light",
            **_VISUAL_ONLY,
        )
        spec.worldbody.add_light(
            name=names.fitting(i),
            type=mujoco.mjtLightType.mjLIGHT_POINT,
            pos=[x, y, h - FITTING_DEPTH_M - lights.source_drop_m],
            dir=[0.0, 0.0, -1.0],
            castshadow=False,
            ambient=[0.0, 0.0, 0.0],
            diffuse=diffuse,
            specular=[0.0, 0.0, 0.0],
            attenuation=[1.0, 0.0, 0.3],
        )


@dataclass(frozen=True)
class Sun:
    """The sunlight of a time of day.

    Attributes:
        elevation_rad: the sun's elevation (0 or less: night; no light).
        direction: (3,) unit vector the light travels along (world frame).
        level: in [0, 1], the light's strength relative to its peak.
    """

    elevation_rad: float
    direction: tuple[float, float, float]
    level: float


def sun(scenario: Scenario) -> Sun:
    """Where the sun is at ``daylight.time_of_day_h``.

    A day runs from 6 h to 18 h; the sun rises to ``max_elevation_deg`` at noon and moves along
    the corridor (+x at noon's east).
    """
    d = scenario.appearance.daylight
    phase = (d.time_of_day_h - 6.0) / 12.0  # 0 sunrise, 0.5 noon, 1 sunset
    elevation = math.radians(d.max_elevation_deg) * math.sin(math.pi * phase)
    azimuth = math.pi * (phase - 0.5)  # 0 at noon: straight through the window
    side = 1.0 if d.window_side == "left" else -1.0
    c = math.cos(elevation)
    direction = (c * math.sin(azimuth), -side * c * math.cos(azimuth), -math.sin(elevation))
    level = max(math.sin(elevation), 0.0) / math.sin(math.radians(d.max_elevation_deg))
    return Sun(elevation, direction, level)


def _daylight(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    d = scenario.appearance.daylight
    s = sun(scenario)
    k = d.peak_diffuse * s.level
    spec.worldbody.add_light(
        name=names.DAYLIGHT,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[scenario.corridor.length_m / 2.0, 0.0, 5.0],
        dir=list(s.direction),
        castshadow=d.shadows,
        ambient=[0.0, 0.0, 0.0],
        diffuse=[k, 0.97 * k, 0.9 * k],
        specular=[0.0, 0.0, 0.0],
    )
    # The windows glow with the day (the plain emission is 0.6).
    spec.material("window").emission = 0.3 + 0.6 * s.level
    if d.shadows:
        spec.visual.quality.shadowsize = 2048


# Head and torso of a pedestrian (m): the head a sphere on top, the body a capsule below it.
_HEAD_RADIUS_M = 0.11
_SKIN_RGB = (0.8, 0.62, 0.5)


def _people(spec: mujoco.MjSpec, people: list[Person]) -> None:
    for i, p in enumerate(people):
        body = spec.worldbody.add_body(
            name=names.person(i),
            mocap=True,
            pos=[p.path_m[0][0], p.path_m[0][1], PARKING_Z_M],
        )
        top = p.height_m - 2.0 * _HEAD_RADIUS_M
        body.add_geom(
            name=names.person(i, "body"),
            type=_CAPSULE,
            # A short, wide person keeps a capsule of some length (MuJoCo refuses a zero one).
            fromto=[
                0.0,
                0.0,
                p.radius_m,
                0.0,
                0.0,
                max(top - p.radius_m * 0.5, p.radius_m + 0.01),
            ],
            size=[p.radius_m, 0.0, 0.0],
            rgba=[*p.rgb, 1.0],
            **_ENVIRONMENT,
        )
        body.add_geom(
            name=names.person(i, "head"),
            type=_SPHERE,
            pos=[0.0, 0.0, p.height_m - _HEAD_RADIUS_M],
            size=[_HEAD_RADIUS_M, 0.0, 0.0],
            rgba=[*_SKIN_RGB, 1.0],
            **_ENVIRONMENT,
        )


def build_into(spec: mujoco.MjSpec, scenario: Scenario) -> None:
    """Adds the scenario's look to the world's spec (nothing when the section is plain)."""
    cfg = scenario.appearance
    if not cfg.active:
        return
    if cfg.materials.active:
        _materials(spec, cfg)
    if cfg.lights.active:
        _lights(spec, scenario)
    if cfg.daylight.active:
        _daylight(spec, scenario)
    if cfg.clutter.active:
        clutter_into(spec, scenario)
    _people(spec, cfg.people)


# --- per tick: the pedestrians ----------------------------------------------------------------


class People:
    """Puts each pedestrian where their schedule has them (or parks them), per control tick.

    Args:
        people: the scenario's pedestrians.
        model: the compiled world (their mocap bodies ``person_<i>``).
    """

    def __init__(self, people: list[Person], model: mujoco.MjModel) -> None:
        self.people = list(people)
        self._mocap = [
            int(model.body_mocapid[model.body(names.person(i)).id]) for i in range(len(self.people))
        ]
        self._paths = []
        for p in self.people:
            pts = np.asarray(p.path_m, float)
            seg = np.hypot(*np.diff(pts, axis=0).T)
            self._paths.append((pts, np.concatenate([[0.0], np.cumsum(seg)])))

    def position(self, i: int, t_s: float) -> tuple[float, float] | None:
        """(x, y) of pedestrian ``i`` at ``t_s``, or None when they are not in the corridor."""
        p = self.people[i]
        pts, s = self._paths[i]
        if t_s < p.start_s:
            return None
        walked = (t_s - p.start_s) * p.speed_mps
        if walked > s[-1]:
            return (float(pts[-1, 0]), float(pts[-1, 1])) if p.stay else None
        x = float(np.interp(walked, s, pts[:, 0]))
        y = float(np.interp(walked, s, pts[:, 1]))
        return x, y

    def place(self, data: mujoco.MjData) -> bool:
        """Moves the pedestrians to where they are at ``data.time``; True if any moved."""
        if not self._mocap:
            return False
        t = data.time + 1e-9
        moved = False
        for i, mocap in enumerate(self._mocap):
            xy = self.position(i, t)
            pos = (
                (xy[0], xy[1], 0.0) if xy is not None else (*self.people[i].path_m[0], PARKING_Z_M)
            )
            if tuple(data.mocap_pos[mocap]) != pos:
                data.mocap_pos[mocap] = pos
                moved = True
        return moved


# --- randomisation ----------------------------------------------------------------------------

_WALL_PALETTE = (
    (0.82, 0.8, 0.74),
    (0.78, 0.84, 0.76),
    (0.76, 0.8, 0.86),
    (0.86, 0.78, 0.68),
    (0.8, 0.8, 0.8),
    (0.9, 0.86, 0.72),
)
_FLOOR_PALETTE = ((0.55, 0.52, 0.47), (0.45, 0.5, 0.45), (0.6, 0.45, 0.35), (0.4, 0.42, 0.48))


def draw_appearance(cfg: AppearanceConfig, rng: np.random.Generator) -> AppearanceConfig:
    """A look drawn for one run (domain randomisation of appearance, as gym-duckietown's).

    Always drawn: the ceiling (tiles, plaster or flat), wall and floor finishes, their colours
    and the textures' seed. Drawn where the section has them on: the fittings' brightness and
    colour temperature, the time of day (± 3 h) and the sunlight's strength, the clutter's places
    and colours (a new seed) and how much there is (× 0.5 to 1.5). Pedestrians and the camera
    response stay as given. The same number of draws whatever is on.
    """
    u = rng.random(16)
    ceiling = ("tiles", "plaster", "flat")[int(u[0] * 3)]
    walls = ("flat", "plaster")[int(u[1] * 2)]
    floor = ("checker", "terrazzo", "linoleum")[int(u[2] * 3)]
    grey = 0.72 + 0.2 * u[3]
    tint = 1.0 + 0.04 * (u[4] - 0.5)
    ceiling_rgb = [grey, grey, float(np.clip(grey * tint, 0.0, 1.0))]
    wall = np.asarray(_WALL_PALETTE[int(u[5] * len(_WALL_PALETTE))]) * (0.9 + 0.15 * u[6])
    floor_rgb = _FLOOR_PALETTE[int(u[7] * len(_FLOOR_PALETTE))]
    seeds = rng.integers(0, 2**31 - 1, 2)
    materials = cfg.materials.model_copy(
        update={
            "ceiling": ceiling,
            "walls": walls,
            "floor": floor,
            "ceiling_rgb": [float(v) for v in ceiling_rgb],
            "wall_rgb": [float(v) for v in np.clip(wall, 0.0, 1.0)],
            "floor_rgb": list(floor_rgb),
            "texture_seed": int(seeds[0]),
        }
    )
    update: dict = {"materials": materials}
    if cfg.lights.active:
        warmth = 0.08 * (u[8] - 0.5)  # cool to warm white
        rgb = [1.0, float(np.clip(0.98 - warmth / 2, 0, 1)), float(np.clip(0.92 - warmth, 0, 1))]
        update["lights"] = cfg.lights.model_copy(
            update={
                "emission": float(cfg.lights.emission * (0.7 + 0.3 * u[9])),
                "source_diffuse": float(cfg.lights.source_diffuse * (0.6 + 0.8 * u[10])),
                "rgb": rgb,
            }
        )
    if cfg.daylight.active:
        hour = float(np.clip(cfg.daylight.time_of_day_h + 6.0 * (u[11] - 0.5), 0.0, 24.0))
        update["daylight"] = cfg.daylight.model_copy(
            update={
                "time_of_day_h": hour,
                "peak_diffuse": float(cfg.daylight.peak_diffuse * (0.5 + 0.7 * u[12])),
            }
        )
    if cfg.clutter.active:
        scale = 0.5 + u[13]
        cl = cfg.clutter
        update["clutter"] = cl.model_copy(
            update={
                "seed": int(seeds[1]),
                "doors_per_10m": min(cl.doors_per_10m * scale, 10.0),
                "notice_boards_per_10m": min(cl.notice_boards_per_10m * scale, 10.0),
                "signs_per_10m": min(cl.signs_per_10m * scale, 10.0),
            }
        )
    return cfg.model_copy(update=update)
