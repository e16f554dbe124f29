"""World building: the corridor scene plus the scenario's parts, added with ``mujoco.MjSpec``.

``models/corridor/scene.xml`` (which includes the robot) holds what every scenario shares; this
module adds what depends on the scenario: floor size, walls, ceiling, beacons, interference objects,
obstacles, the camera height, the rangefinders' range and the track friction.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.plant import appearance, reality
from agvsim.records import InstalledBeacon
from agvsim.scenario import BEACON_THICKNESS_M, Scenario, landmark_layout
from agvsim.timing import physics_step_s, profile_of

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_MESH = mujoco.mjtGeom.mjGEOM_MESH

WALL_THICKNESS_M = 0.1
# Beacon discs are 48-gon prisms (a mesh): MuJoCo's cylinders cost ~7x more to render on llvmpipe.
BEACON_SEGMENTS = 48
# Collision bits (models/agv/agv.xml): bit 1 floor <-> tracks, bit 2 AGV <-> walls and obstacles.
# Walls and obstacles only receive (contype 0), so they never collide with each other or the floor.
_ENVIRONMENT = {"contype": 0, "conaffinity": 2}
_VISUAL_ONLY = {"contype": 0, "conaffinity": 0}
# Obstacles not present yet are parked here, far below the floor where no ray or contact finds them.
OBSTACLE_PARKING_Z_M = -50.0
# The scenario's fields that no part of the world builder reads: runs differing only in them (a
# sweep's gains, a batch's seeds) share one compiled world (build_model).
_NOT_THE_WORLD = {
    "name",
    "description",
    "seed",
    "duration_s",
    "mode",
    "perception",
    "control",
    "manual",
    "semi_automatic",
}
# The worlds compiled last in this process, by the rest of the scenario (as JSON); a few, so that
# randomised worlds (each one different) do not pile up.
_COMPILED: OrderedDict[str, tuple[mujoco.MjModel, WorldInfo]] = OrderedDict()
_COMPILED_KEPT = 4


@dataclass(frozen=True)
class WorldInfo:
    """What the world builder placed, for the runner, the plots and ground truth.

    Attributes:
        beacons: the beacons as installed (:func:`agvsim.scenario.landmark_layout`).
        obstacle_poses: (x, y, z) of each obstacle's centre when present.
        fault_poses: fault index → (x, y, z) of the body it brings (occluder or distractor).
    """

    beacons: list[InstalledBeacon] = field(default_factory=list)
    obstacle_poses: list[tuple[float, float, float]] = field(default_factory=list)
    fault_poses: dict[int, tuple[float, float, float]] = field(default_factory=dict)


def _yaw_quat(yaw: float) -> list[float]:
    return [math.cos(yaw / 2.0), 0.0, 0.0, math.sin(yaw / 2.0)]


def add_disc_mesh(spec: mujoco.MjSpec, name: str, radius: float) -> None:
    """A disc of the beacon thickness centred on its origin, axis along z, as a polygon prism."""
    a = 2.0 * np.pi * np.arange(BEACON_SEGMENTS) / BEACON_SEGMENTS
    # Scale the polygon so its area equals the circle's: its centroid and size then match a disc.
    rp = radius * np.sqrt(2.0 * np.pi / (BEACON_SEGMENTS * np.sin(2.0 * np.pi / BEACON_SEGMENTS)))
    ring = np.stack([rp * np.cos(a), rp * np.sin(a)], axis=1)
    half = BEACON_THICKNESS_M / 2.0
    z = np.full(len(a), half)
    verts = np.concatenate([np.c_[ring, -z], np.c_[ring, z]])
    spec.add_mesh(name=name, uservert=verts.ravel().tolist())


def build_spec(scenario: Scenario) -> tuple[mujoco.MjSpec, WorldInfo]:
    """Builds the MjSpec of the scenario's world (not compiled)."""
    spec = mujoco.MjSpec.from_file(str(names.SCENE_XML))
    spec.option.timestep = physics_step_s(scenario.timing)
    profile = profile_of(scenario.timing)
    if profile.impratio is not None:
        spec.option.impratio = profile.impratio
    for option, value in profile.options:
        setattr(spec.option, option, value)
    for stage in profile.disable:
        spec.option.disableflags |= int(getattr(mujoco.mjtDisableBit, stage))
    c = scenario.corridor
    half_w = c.width_m / 2.0
    world = spec.worldbody

    floor = spec.geom(names.FLOOR_GEOM)
    floor.size = [c.length_m / 2.0 + 1.0, half_w + 1.0, 0.05]
    floor.pos = [c.length_m / 2.0, 0.0, 0.0]
    floor.friction = [scenario.agv.track_friction, 0.005, 0.0001]
    for track in names.TRACK_FRICTION_GEOMS:
        spec.geom(track).friction = [scenario.agv.track_friction, 0.005, 0.0001]

    # Walls, end walls and ceiling: boxes whose inner faces bound the corridor exactly.
    t = WALL_THICKNESS_M
    h = c.ceiling_height_m
    walls = {
        "left": (
            [c.length_m / 2.0, half_w + t / 2.0, h / 2.0],
            [c.length_m / 2.0 + t, t / 2.0, h / 2.0],
        ),
        "right": (
            [c.length_m / 2.0, -half_w - t / 2.0, h / 2.0],
            [c.length_m / 2.0 + t, t / 2.0, h / 2.0],
        ),
        "start": ([-t / 2.0, 0.0, h / 2.0], [t / 2.0, half_w, h / 2.0]),
        "end": ([c.length_m + t / 2.0, 0.0, h / 2.0], [t / 2.0, half_w, h / 2.0]),
    }
    for wall, (pos, size) in walls.items():
        world.add_geom(
            name=names.wall(wall),
            type=_BOX,
            pos=pos,
            size=size,
            material="wall",
            **_ENVIRONMENT,
        )
    world.add_geom(
        name="ceiling",
        type=_BOX,
        pos=[c.length_m / 2.0, 0.0, h + t / 2.0],
        size=[c.length_m / 2.0 + t, half_w + t, t / 2.0],
        material="ceiling",
        **_VISUAL_ONLY,
    )

    # Interference on the walls: thin panels standing 1 cm proud of the wall face.
    for i, obj in enumerate(c.interference):
        sign = 1.0 if obj.side == "left" else -1.0
        depth = 0.02 if obj.kind == "window" else 0.08
        world.add_geom(
            name=f"{obj.kind}_{i}",
            type=_BOX,
            pos=[obj.x_m, sign * (half_w - depth / 2.0), obj.bottom_m + obj.height_m / 2.0],
            size=[obj.width_m / 2.0, depth / 2.0, obj.height_m / 2.0],
            material=obj.kind,
            **_VISUAL_ONLY,
        )

    # Beacons: flat discs whose lower face is at the mounting height.
    beacons = landmark_layout(scenario)
    add_disc_mesh(spec, "beacon_disc", scenario.landmarks.disc_diameter_m / 2.0)
    for b in beacons:
        x, y, z = b.world_xyz
        world.add_geom(
            name=names.beacon(b.id),
            type=_MESH,
            meshname="beacon_disc",
            pos=[x, y, z + BEACON_THICKNESS_M / 2.0],
            rgba=[*b.rgb, 1.0],
            material="beacon",
            **_VISUAL_ONLY,
        )

    # Obstacles: mocap bodies, so that they can appear and disappear during a run.
    poses = []
    for i, ob in enumerate(scenario.obstacles):
        pose = (ob.position_m[0], ob.position_m[1], ob.elevation_m + ob.size_m[2] / 2.0)
        poses.append(pose)
        body = world.add_body(
            name=names.obstacle(i),
            mocap=True,
            pos=[pose[0], pose[1], OBSTACLE_PARKING_Z_M],
            quat=_yaw_quat(math.radians(ob.yaw_deg)),
        )
        body.add_geom(
            name=names.obstacle(i, "box"),
            type=_BOX,
            size=[s / 2.0 for s in ob.size_m],
            material="obstacle",
            **_ENVIRONMENT,
        )

    fault_poses = _add_fault_bodies(spec, scenario, beacons)

    # Camera height: move the lens and its housing, stretch the mast below it.
    cam = spec.camera(names.CAMERA)
    z_cam = scenario.camera.height_m
    cam.pos = [cam.pos[0], cam.pos[1], z_cam]
    housing = spec.geom(names.CAMERA_HOUSING_GEOM)
    housing.pos = [housing.pos[0], housing.pos[1], z_cam - housing.size[1]]
    mast = spec.geom(names.MAST_GEOM)
    mast_bottom = 0.31
    mast_top = z_cam - 2.0 * housing.size[1]
    mast.size = [mast.size[0], max(mast_top - mast_bottom, 0.01) / 2.0, 0.0]
    mast.pos = [mast.pos[0], mast.pos[1], (mast_top + mast_bottom) / 2.0]

    for sensor in names.RANGE_SENSORS:
        spec.sensor(sensor).cutoff = scenario.agv.range_sensors.max_range_m

    start = scenario.agv.start
    body = spec.body(names.AGV_BODY)
    body.pos = [start.x_m, start.y_m, 0.0]
    body.quat = _yaw_quat(math.radians(start.yaw_deg))
    reality.build_into(spec, scenario)  # the reality gap's geometry (nothing when it is off)
    appearance.build_into(spec, scenario)  # the look (docs/appearance.md; nothing when off)
    return spec, WorldInfo(beacons=beacons, obstacle_poses=poses, fault_poses=fault_poses)


# An occluder is a dark panel this far below the beacon's face, this many disc diameters across.
OCCLUDER_DROP_M = 0.12
OCCLUDER_SCALE = 2.5


def _add_fault_bodies(
    spec: mujoco.MjSpec, scenario: Scenario, beacons: list[InstalledBeacon]
) -> dict[int, tuple[float, float, float]]:
    """Mocap bodies for the faults that bring something into view, parked until their onset."""
    poses = {}
    diameter = scenario.landmarks.disc_diameter_m
    for i, fault in enumerate(scenario.faults):
        if fault.kind not in ("beacon_occluded", "colour_distractor"):
            continue
        b = beacons[fault.beacon_id]
        x, y, z = b.world_xyz
        body = spec.worldbody.add_body(
            name=names.fault(i), mocap=True, pos=[x, y, OBSTACLE_PARKING_Z_M]
        )
        if fault.kind == "beacon_occluded":
            half = OCCLUDER_SCALE * diameter / 2.0
            poses[i] = (x, y, z - OCCLUDER_DROP_M)
            body.add_geom(
                name=names.fault(i, "occluder"),
                type=_BOX,
                size=[half, half, 0.005],
                rgba=[0.2, 0.2, 0.2, 1.0],
                material="obstacle",
                **_VISUAL_ONLY,
            )
        else:
            poses[i] = (x, y + fault.strength(), z + BEACON_THICKNESS_M / 2.0)
            body.add_geom(
                name=names.fault(i, "distractor"),
                type=_MESH,
                meshname="beacon_disc",
                rgba=[*b.rgb, 1.0],
                material="beacon",
                **_VISUAL_ONLY,
            )
    return poses


def build_model(scenario: Scenario) -> tuple[mujoco.MjModel, WorldInfo]:
    """Compiles the scenario's world; its beacons know their geom ids.

    A world compiled before in this process (the same scenario but for the fields the builder
    never reads) is copied instead (about 1 ms against 15): MuJoCo compiles deterministically, so
    the copy is the model compiling would give, bit for bit, and each caller owns its copy.
    """
    # The profile as it is now, too (what a benchmark or a test that tries settings changes).
    key = scenario.model_dump_json(exclude=_NOT_THE_WORLD) + repr(profile_of(scenario.timing))
    compiled = _COMPILED.get(key)
    if compiled is None:
        compiled = _COMPILED[key] = _compile(scenario)
        while len(_COMPILED) > _COMPILED_KEPT:
            _COMPILED.popitem(last=False)
    else:
        _COMPILED.move_to_end(key)
    model, info = compiled
    return copy.deepcopy(model), WorldInfo(
        list(info.beacons), list(info.obstacle_poses), dict(info.fault_poses)
    )


def _compile(scenario: Scenario) -> tuple[mujoco.MjModel, WorldInfo]:
    """:func:`build_model` without the process's worlds: the spec, compiled."""
    spec, info = build_spec(scenario)
    model = spec.compile()
    _check_skipped_stages(model, profile_of(scenario.timing).disable)
    beacons = [dataclasses.replace(b, geom=model.geom(names.beacon(b.id)).id) for b in info.beacons]
    return model, dataclasses.replace(info, beacons=beacons)


def _check_skipped_stages(model: mujoco.MjModel, disabled: tuple[str, ...]) -> None:
    """Raises if the profile skips a stage the world uses (agvsim.timing.UNUSED_STAGES)."""
    used = {
        "mjDSBL_EQUALITY": model.neq > 0,
        "mjDSBL_LIMIT": bool(model.jnt_limited.any()),
        "mjDSBL_FRICTIONLOSS": bool(model.dof_frictionloss.any()),
        "mjDSBL_ACTUATION": model.nu > 0,
        "mjDSBL_ISLAND": model.ntree > 1,  # more than one kinematic tree (the AGV)
    }
    clash = [stage for stage in disabled if used.get(stage, False)]
    if clash:
        raise RuntimeError(f"the physics profile skips {clash}, which this world uses")


def unnamed_elements(model: mujoco.MjModel) -> list[str]:
    """Elements without a name (every body but the world, geom, site, camera, actuator, sensor)."""
    missing = []
    kinds = {
        "body": (mujoco.mjtObj.mjOBJ_BODY, model.nbody, 1),
        "geom": (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom, 0),
        "site": (mujoco.mjtObj.mjOBJ_SITE, model.nsite, 0),
        "camera": (mujoco.mjtObj.mjOBJ_CAMERA, model.ncam, 0),
        "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu, 0),
        "sensor": (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor, 0),
    }
    for kind, (obj, count, first) in kinds.items():
        missing += [
            f"{kind} {i}" for i in range(first, count) if not mujoco.mj_id2name(model, obj, i)
        ]
    return missing


def yaw_from_quat(quat: Sequence[float] | np.ndarray) -> float:
    """Yaw (rad) of a (w, x, y, z) quaternion."""
    w, x, y, z = quat
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
