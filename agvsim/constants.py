"""Names in the MJCF models that Python uses, in one place (resolved to ids once at load time)."""

from __future__ import annotations

from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
SCENE_XML = MODELS_DIR / "corridor" / "scene.xml"

AGV_BODY = "agv"
AGV_FREEJOINT = "agv_root"
TRACK_LEFT_GEOM = "track_left"
TRACK_RIGHT_GEOM = "track_right"
CHASSIS_GEOM = "chassis_collision"
FLOOR_GEOM = "floor"
CAMERA = "fisheye_up"
CAMERA_HOUSING_GEOM = "camera_housing"
MAST_GEOM = "mast"
BASE_SITE = "base"
# The fish-eye renderer draws with this light only (it must be the model's first light).
FISHEYE_LIGHT = "light_ceiling"

# Range sensors: the site and the sensor share the name; this order is the CSV column order.
RANGE_SENSORS = (
    "range_front",
    "range_front_left",
    "range_front_right",
    "range_left",
    "range_right",
)

# The first three look forward: the protective stop watches them.
FRONT_RANGE_SENSORS = RANGE_SENSORS[:3]

WALL_PREFIX = "wall_"
OBSTACLE_PREFIX = "obstacle_"
BEACON_PREFIX = "beacon_"
# Bodies that faults bring into the world (occluders, distractors): fault_<index in faults>.
FAULT_PREFIX = "fault_"
