"""The fish-eye camera: cube-face rendering with MuJoCo, one ``cv2.remap`` into the lens image.

MuJoCo renders only pinhole cameras (mujoco#1859), so the 185° lens is made of up to five pinhole
faces around the lens centre (:mod:`agvsim.plant.cubemap` chooses and lays them out); nothing looks
down. All of them are drawn into one offscreen atlas after a single scene update and read back
once; a look-up table built once per lens maps every fish-eye pixel to its atlas position. The
beacons' true pixels beside each frame come from :mod:`agvsim.plant.ground_truth`.

Two render modes (``camera.render``): ``full`` renders the whole 185° image (video, Rerun,
``agvsim render``, image observations); ``zone`` renders only the cone that perception reads, the
valid zone plus a margin (θ ≤ ``max_theta``), with the fewest faces that cover it (one wide zenith
face up to ~70°) at a lower face density, and remaps only the cone's bounding box: the image
stays 720×576, black outside the cone.

Frames: the camera frame is OpenCV's (docs/architecture.md#frames): x along u, y along v, z up out
of the lens.
A face is drawn with an OpenGL camera (x right, y up, looking along -z).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import cv2
import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.perception.lens import Lens
from agvsim.plant.camera_response import CameraResponse, LightPicker
from agvsim.plant.cubemap import FAR_M, NEAR_M, layout_for
from agvsim.plant.ground_truth import beacon_ground_truth
from agvsim.plant.image_effects import ImageEffects
from agvsim.records import InstalledBeacon
from agvsim.scenario import CameraConfig, camera_lens
from agvsim.scenario.appearance_sections import AppearanceConfig

# OpenCV camera frame from MuJoCo's camera frame: y and z negated.
CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


def world_from_camera(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """(4, 4) pose in the world of MuJoCo camera ``cam_id``'s OpenCV-style frame.

    The frame: docs/architecture.md#frames.
    """
    t = np.eye(4)
    t[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ CV_FROM_MJ
    t[:3, 3] = data.cam_xpos[cam_id]
    return t


def body_from_camera(model: mujoco.MjModel) -> np.ndarray:
    """(4, 4) pose of the camera's OpenCV-style frame in the AGV's body frame, as built.

    The true mount (the reality gap's tilt and offset included; a compliant mast at rest), from
    the model's kinematics at its reference configuration.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    body = model.body(names.AGV_BODY).id
    world_from_body = np.eye(4)
    world_from_body[:3, :3] = data.xmat[body].reshape(3, 3)
    world_from_body[:3, 3] = data.xpos[body]
    return np.linalg.inv(world_from_body) @ world_from_camera(data, model.camera(names.CAMERA).id)


class FisheyeRenderer:
    """Renders the fish-eye image (and an id mask) from the AGV's upward camera.

    Create it after any ``fork`` (EGL contexts do not survive one) and close it when done.

    Args:
        model: the compiled world (its offscreen buffer is enlarged to the atlas if needed).
        lens: the lens model.
        supersample: face focal length relative to the lens focal length.
        camera: name of the MuJoCo camera that gives the lens pose.
        max_theta: None renders the whole lens (``full``); else only the cone θ ≤ ``max_theta``
            (rad; ``zone``): :func:`layout_for`.
    """

    # Renderers made and not yet closed, for leak checks (:func:`open_renderers`).
    _open: ClassVar[int] = 0

    def __init__(
        self,
        model: mujoco.MjModel,
        lens: Lens,
        *,
        supersample: float = 1.0,
        camera: str = names.CAMERA,
        max_theta: float | None = None,
    ) -> None:
        self.model = model
        self.lens = lens
        self.supersample = supersample
        self.max_theta = max_theta
        self.layout = layout_for(lens, supersample, max_theta)
        lay = self.layout
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, lay.atlas_width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, lay.atlas_height)
        self._gl = mujoco.GLContext(lay.atlas_width, lay.atlas_height)
        self._gl.make_current()
        # No multisampling for the faces (it doubles the read-back cost on llvmpipe; the remap
        # interpolates anyway). The setting is read when the context is made: restore it after.
        samples, model.vis.quality.offsamples = model.vis.quality.offsamples, 0
        try:
            self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        finally:
            model.vis.quality.offsamples = samples
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=max(1000, 2 * model.ngeom))
        self._option = mujoco.MjvOption()
        # Only the world is seen: the robot's own visual (2) and collision (3) groups sit below
        # the lens, and decorations (frames, contact points) are not part of the image.
        self._option.geomgroup[2] = 0
        self._option.geomgroup[3] = 0
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera_name = camera
        self._camera.fixedcamid = model.camera(camera).id
        self._cam_id = self._camera.fixedcamid
        self._catmask = int(mujoco.mjtCatBit.mjCAT_STATIC | mujoco.mjtCatBit.mjCAT_DYNAMIC)
        self._atlas = np.empty((lay.atlas_height, lay.atlas_width, 3), np.uint8)
        self._full = mujoco.MjrRect(0, 0, lay.atlas_width, lay.atlas_height)
        self._rects = [mujoco.MjrRect(f.x0, f.y0, f.width, f.height) for f in lay.faces]
        # None: draw with light_ceiling alone; else the appearance's picker of the lights drawn.
        self.lights: LightPicker | None = None
        if model.nlight == 0 or model.light(0).name != names.FISHEYE_LIGHT:
            raise ValueError(f"the model's first light must be {names.FISHEYE_LIGHT!r}")
        self._closed = False
        FisheyeRenderer._open += 1

    def rebind(self, model: mujoco.MjModel) -> None:
        """Renders ``model`` from now on, in the GL context the renderer keeps.

        ``model`` has the same assets and sizes as the one the renderer was made for (the same
        world compiled again).
        """
        if self._closed:
            raise RuntimeError("the renderer is closed")
        lay = self.layout
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, lay.atlas_width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, lay.atlas_height)
        if model.nlight == 0 or model.light(0).name != names.FISHEYE_LIGHT:
            raise ValueError(f"the model's first light must be {names.FISHEYE_LIGHT!r}")
        self._cam_id = self._camera.fixedcamid = model.camera(self._camera_name).id
        self.model = model

    # --- poses ---------------------------------------------------------------------------------

    def world_from_camera(self, data: mujoco.MjData) -> np.ndarray:
        """(4, 4) rigid transform of the OpenCV-style camera frame in the world."""
        return world_from_camera(data, self._cam_id)

    # --- rendering -----------------------------------------------------------------------------

    def _draw_faces(self, data: mujoco.MjData, segmentation: bool) -> np.ndarray:
        if self._closed:
            raise RuntimeError("the renderer is closed")
        self._gl.make_current()
        scn = self._scene
        lights = self.lights
        if lights is not None:
            lights.select(self.model, data, data.cam_xpos[self._cam_id])
        mujoco.mjv_updateScene(
            self.model, data, self._option, None, self._camera, self._catmask, scn
        )
        if lights is None:
            scn.nlight = 1  # light_ceiling only: every further light costs ~1 ms on llvmpipe
        else:
            lights.restore(self.model)
        scn.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = segmentation
        scn.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = segmentation
        world_from_cam = self.world_from_camera(data)
        r_wc, pos = world_from_cam[:3, :3], world_from_cam[:3, 3]
        for face, rect in zip(self.layout.faces, self._rects, strict=True):
            forward = r_wc @ -face.gl_from_cam[2]
            up = r_wc @ face.gl_from_cam[1]
            for glcam in scn.camera:
                glcam.pos[:] = pos
                glcam.forward[:] = forward
                glcam.up[:] = up
                glcam.orthographic = 0
                glcam.frustum_near = NEAR_M
                glcam.frustum_far = FAR_M
                glcam.frustum_center = NEAR_M * (face.tx0 + face.tx1) / 2.0
                glcam.frustum_width = NEAR_M * (face.tx1 - face.tx0) / 2.0
                glcam.frustum_bottom = NEAR_M * face.ty0
                glcam.frustum_top = NEAR_M * face.ty1
            mujoco.mjr_render(rect, scn, self._ctx)
        mujoco.mjr_readPixels(self._atlas, None, self._full, self._ctx)
        return self._atlas

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The fish-eye image: (H, W, 3) uint8 RGB, black outside the image circle (a new array)."""
        atlas = self._draw_faces(data, segmentation=False)
        return self.remap(atlas)

    def remap(self, atlas: np.ndarray) -> np.ndarray:
        """The fish-eye image from a drawn atlas: (H, W, 3) uint8, a new array.

        Only the look-up table's box is remapped; the rest is black.
        """
        lay = self.layout
        warped = cv2.remap(
            atlas,
            lay.map1,
            lay.map2,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        if lay.full_box:
            return warped
        r0, r1, c0, c1 = lay.box
        image = np.zeros((self.lens.height, self.lens.width, 3), np.uint8)
        image[r0:r1, c0:c1] = warped
        return image

    def render_geom_ids(self, data: mujoco.MjData) -> np.ndarray:
        """Per-pixel id of the geom seen: (H, W) int16, -1 for nothing or outside the circle.

        Made through the same look-up table as the image, with nearest-neighbour sampling.
        """
        atlas = self._draw_faces(data, segmentation=True)
        # mjRND_IDCOLOR encodes (segid + 1) in the 24-bit colour; segid indexes the scene's geoms.
        code = (
            atlas[..., 0].astype(np.int32)
            | (atlas[..., 1].astype(np.int32) << 8)
            | (atlas[..., 2].astype(np.int32) << 16)
        )
        scn = self._scene
        seg_to_geom = np.full(scn.ngeom + 1, -1, np.int16)
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                seg_to_geom[g.segid + 1] = g.objid
        code = np.where(code <= scn.ngeom, code, 0)
        ids = seg_to_geom[code].astype(np.int16)
        lay = self.layout
        warped = cv2.remap(
            ids,
            lay.map_x,
            lay.map_y,
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=-1,
        )
        if lay.full_box:
            return warped
        r0, r1, c0, c1 = lay.box
        out = np.full((self.lens.height, self.lens.width), -1, np.int16)
        out[r0:r1, c0:c1] = warped
        return out

    # --- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        """Frees the GL context (idempotent)."""
        if not self._closed:
            self._closed = True
            self._gl.make_current()  # the MjrContext's GL objects belong to this context
            self._ctx.free()
            self._gl.free()
            FisheyeRenderer._open -= 1

    def __enter__(self) -> FisheyeRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- renderers kept from run to run (sweep and tune workers) ------------------------------------

# Making a renderer costs ~0.3-0.5 s (MuJoCo's GL context uploads the model's assets; the first
# frame compiles the shaders): a worker that runs many short runs keeps its renderers. A kept
# renderer serves a new model with the same assets and sizes (the same world, compiled again:
# the same scenario geometry), for the same look-up table. Keyed by both; None: not keeping.
_kept: dict[tuple, list[FisheyeRenderer]] | None = None


def keep_renderers() -> None:
    """From now on this process keeps the renderers its cameras close.

    They serve later cameras of the same world (:class:`Camera`); :func:`release_kept_renderers`
    frees them. Idempotent.
    """
    global _kept
    if _kept is None:
        _kept = {}


def release_kept_renderers() -> None:
    """Frees the kept renderers and stops keeping them."""
    global _kept
    kept, _kept = _kept, None
    for renderers in (kept or {}).values():
        for r in renderers:
            r.close()


def _assets_key(model: mujoco.MjModel) -> tuple:
    """What a renderer's GL context and scene were built from: the sizes and the assets."""
    sizes = (
        model.ngeom,
        model.nmesh,
        model.ntex,
        model.nmat,
        model.nhfield,
        model.nskin,
        model.nlight,
        model.ncam,
        model.nflex,
    )
    digest = hash(
        b"".join(
            np.ascontiguousarray(a).tobytes()
            for a in (
                model.mesh_vert,
                model.mesh_face,
                model.tex_data,
                model.hfield_data,
                model.tex_height,
                model.tex_width,
                model.geom_type,
                model.geom_dataid,
            )
        )
    )
    return (*sizes, digest)


def _renderer(
    model: mujoco.MjModel, lens: Lens, supersample: float, max_theta: float | None
) -> FisheyeRenderer:
    """A kept renderer for ``model`` and this look-up table, or a new one."""
    if _kept is not None:
        key = (_assets_key(model), lens, supersample, max_theta)
        free = _kept.get(key)
        if free:
            renderer = free.pop()
            renderer.rebind(model)
            return renderer
    return FisheyeRenderer(model, lens, supersample=supersample, max_theta=max_theta)


def _release(renderer: FisheyeRenderer) -> None:
    """Closes ``renderer``, or keeps it for a later camera (:func:`keep_renderers`)."""
    if _kept is None or renderer._closed:
        renderer.close()
        return
    key = (_assets_key(renderer.model), renderer.lens, renderer.supersample, renderer.max_theta)
    _kept.setdefault(key, []).append(renderer)


def open_renderers() -> int:
    """How many :class:`FisheyeRenderer` are open: made and not yet closed.

    For leak checks: a process that closes every camera (or env) it made returns to its count.
    """
    return FisheyeRenderer._open


# --- ground truth ---------------------------------------------------------------------------------


def beacon_id_mask(
    geom_ids: np.ndarray, model: mujoco.MjModel, beacons: Sequence[InstalledBeacon]
) -> np.ndarray:
    """Turns a per-pixel geom-id image into a per-pixel beacon-id mask ((H, W) int16, -1: none)."""
    lut = np.full(model.ngeom + 1, -1, np.int16)
    for b in beacons:
        lut[b.geom] = b.id
    return lut[np.where(geom_ids >= 0, geom_ids, model.ngeom)]


# --- the camera of a scenario ---------------------------------------------------------------------


def zone_layout_args(config: CameraConfig, zone_rad: float) -> tuple[float, float | None]:
    """(face supersample, max θ) of the ``zone`` render for a valid zone of ``zone_rad``.

    The cone is the zone plus ``config.zone_margin_deg`` (room for the particle filters' discs
    around a beacon at the zone's rim); past the lens's half field of view it is the whole lens.
    """
    max_theta = zone_rad + math.radians(config.zone_margin_deg)
    if max_theta >= camera_lens(config).half_fov_rad:
        max_theta = None
    return config.zone_supersample, max_theta


@dataclass(frozen=True)
class Frame:
    """One camera frame with its ground truth.

    Attributes:
        t_s: simulated time of the exposure.
        image: (H, W, 3) uint8 RGB fish-eye image.
        world_from_camera: (4, 4) pose of the camera frame (OpenCV style) in the world.
        landmarks_uv: per beacon, the analytic ``[u, v]`` of its face centre, or None.
        box: (row0, row1, col0, col1) of the image that holds the picture (``zone``: the
            rendered cone's bounding box, black around it); None: the whole image.
    """

    t_s: float
    image: np.ndarray
    world_from_camera: np.ndarray
    landmarks_uv: list[list[float] | None]
    box: tuple[int, int, int, int] | None = None


class Camera:
    """The scenario's fish-eye camera: renderer, image effects and ground truth together.

    Args:
        model: the compiled world.
        beacons: the world's beacons (:attr:`agvsim.plant.world.WorldInfo.beacons`).
        config: the scenario's camera section.
        rng: generator for the image noise.
        zone_rad: None renders the whole lens (``full``: video, Rerun, ``agvsim render``);
            else the ``zone`` mode: only the cone up to ``zone_rad`` plus the section's
            ``zone_margin_deg``, at ``zone_supersample`` (:func:`zone_layout_args`).
        appearance: the scenario's look: its lights and camera response (None or plain: the
            plain look's one light, no response).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        beacons: list[InstalledBeacon],
        config: CameraConfig,
        rng: np.random.Generator,
        *,
        zone_rad: float | None = None,
        appearance: AppearanceConfig | None = None,
    ) -> None:
        self.model = model
        self.beacons = beacons
        self.lens = camera_lens(config)
        self.effects = ImageEffects(config.effects, self.lens, rng)
        supersample, max_theta = config.face_supersample, None
        if zone_rad is not None:
            supersample, max_theta = zone_layout_args(config, zone_rad)
        self.renderer = _renderer(model, self.lens, supersample, max_theta)
        lay = self.renderer.layout
        self.box = None if lay.full_box else lay.box
        # The appearance's lights and camera response (agvsim.plant.appearance); None: the plain
        # look.
        self.response: CameraResponse | None = None
        self.renderer.lights = None
        if appearance is not None:
            if appearance.lights.active or appearance.daylight.active:
                self.renderer.lights = LightPicker(model, appearance)
            if appearance.camera_response.active:
                period = 1.0 / config.frame_rate_hz
                self.response = CameraResponse(appearance.camera_response, period, lay.inside)
        self._released = False

    def capture(
        self, data: mujoco.MjData, extra_noise_std: float = 0.0, *, truth: bool = True
    ) -> Frame:
        """Renders the frame at the state in ``data``, applies the effects, adds ground truth.

        Args:
            data: the state.
            extra_noise_std: image noise added on top of the configured effects (grey levels).
            truth: work out the beacons' true pixels (:func:`beacon_ground_truth`); False leaves
                ``landmarks_uv`` empty for a caller with a faster way
                (:class:`agvsim.plant.sensing.RenderedSensor`).
        """
        image = self.renderer.render(data)
        if self.response is not None:
            image = self.response.apply(image, self.box)
        if self.effects.active or extra_noise_std > 0:
            image = self.effects.apply(image, extra_noise_std, self.box)
        pose = self.renderer.world_from_camera(data)
        uv = beacon_ground_truth(self.model, data, self.lens, pose, self.beacons) if truth else []
        return Frame(float(data.time), image, pose, uv, self.box)

    def landmark_mask(self, data: mujoco.MjData) -> np.ndarray:
        """Per-pixel beacon id ((H, W) int16, -1: no beacon), through the image's look-up table."""
        ids = self.renderer.render_geom_ids(data)
        return beacon_id_mask(ids, self.model, self.beacons)

    def close(self) -> None:
        """Frees the renderer (or keeps it for the next camera: :func:`keep_renderers`)."""
        if not self._released:
            self._released = True
            _release(self.renderer)

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
