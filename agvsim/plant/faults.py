"""Fault injection: the scenario's ``faults:`` list, applied to the world, the camera and the links.

:class:`FaultInjector` knows, for any simulated time, which faults are in force and what they do:

- in the world (MuJoCo model and data): an occluder panel under a beacon, a beacon removed, the
  ceiling light dimmed or flickering, the track-floor friction lowered, a distractor disc of a
  beacon's colour on the ceiling;
- per camera frame: extra image noise, a dropped frame;
- on the links: extra serial delay, a scale error on the left track encoder;
- on the on-board computer: a jump of its pose estimate (a kidnap), applied once at the onset.

Its random draws (flicker, dropped frames) come from the generator it is given, and only while
a fault that needs them is in force. :func:`agvsim.metrics.fault_report` scores each fault of a
finished run.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from agvsim import constants as names
from agvsim.plant.sim import Simulation
from agvsim.plant.world import OBSTACLE_PARKING_Z_M
from agvsim.scenario import Fault

_EPS = 1e-9
# A removed beacon is moved this far below the floor, where no ray or camera finds it.
_REMOVED_DZ_M = -100.0


@dataclass(frozen=True)
class FrameConditions:
    """What the faults do to one camera frame.

    Attributes:
        dropped: the frame never reaches perception.
        extra_noise_std: image noise added on top of the camera's own (grey levels, 1 σ).
    """

    dropped: bool = False
    extra_noise_std: float = 0.0


_NONE = FrameConditions()  # what no fault does to a frame


def _active(fault: Fault, t: float) -> bool:
    return fault.onset_s - _EPS <= t < fault.end_s - _EPS


class FaultInjector:
    """Applies a scenario's faults to one simulation.

    The faults in force change only where ``t`` crosses an onset or an end: what they give
    (labels, encoder scale, link delay, products of strengths) is worked out once per such
    interval and kept until ``t`` leaves it.

    Args:
        faults: the scenario's faults (validated).
        sim: the simulation they act on (its world holds the fault bodies).
        rng: generator for flicker and dropped frames.
    """

    def __init__(self, faults: list[Fault], sim: Simulation, rng: np.random.Generator) -> None:
        self.faults = list(faults)
        self.sim = sim
        self._rng = rng
        m = sim.model
        self._light = m.light(names.FISHEYE_LIGHT).id
        self._ambient = m.light_ambient[self._light].copy()
        self._diffuse = m.light_diffuse[self._light].copy()
        self._light_scale = 1.0  # the scale the light is at now
        self._friction_geoms = [
            m.geom(g).id for g in (names.FLOOR_GEOM, *names.TRACK_FRICTION_GEOMS)
        ]
        self._friction = m.geom_friction[self._friction_geoms, 0].copy()
        self._beacon_geom = {
            i: m.geom(names.beacon(f.beacon_id)).id
            for i, f in enumerate(self.faults)
            if f.kind == "beacon_missing"
        }
        self._beacon_z = {i: float(m.geom_pos[g, 2]) for i, g in self._beacon_geom.items()}
        self._mocap = {i: m.body_mocapid[m.body(names.fault(i)).id] for i in sim.info.fault_poses}
        self._applied: tuple[int, ...] = ()  # the faults put into the world by update()
        self._jumped = [False] * len(self.faults)
        self._jumps = [i for i, f in enumerate(self.faults) if f.kind == "estimate_jump"]
        # A fault is in force for onset - eps <= t < end - eps (the same sums as _active).
        self._windows = [(f.onset_s - _EPS, f.end_s - _EPS) for f in self.faults]
        self._edges = sorted({e for w in self._windows for e in w})
        self._span = (math.inf, -math.inf)  # [lo, hi): where self._in_force holds
        self._in_force: tuple[int, ...] = ()
        self._cache: dict[str, Any] = {}

    def _at(self, t: float) -> tuple[int, ...]:
        """The faults in force at ``t`` (indices); the interval's cache is reset on leaving it."""
        lo, hi = self._span
        if not lo <= t < hi:
            self._in_force = tuple(i for i, (a, b) in enumerate(self._windows) if a <= t < b)
            k = bisect.bisect_right(self._edges, t)
            lo = self._edges[k - 1] if k else -math.inf
            hi = self._edges[k] if k < len(self._edges) else math.inf
            self._span = (lo, hi)
            self._cache = {}
        return self._in_force

    def active(self, t: float) -> list[int]:
        """Indices of the faults in force at ``t``."""
        return list(self._at(t))

    def labels(self, t: float) -> str:
        """The faults in force, as ``index:kind`` separated by spaces (for ``trajectory.csv``)."""
        if not self.faults:
            return ""
        self._at(t)
        if "labels" not in self._cache:
            self._cache["labels"] = " ".join(f"{i}:{self.faults[i].kind}" for i in self._in_force)
        return self._cache["labels"]

    def _product(self, kind: str, t: float) -> float:
        self._at(t)
        key = "product:" + kind
        if key not in self._cache:
            out = 1.0
            for i in self._in_force:
                f = self.faults[i]
                if f.kind == kind:
                    out *= f.strength()
            self._cache[key] = out
        return self._cache[key]

    def _sum(self, kind: str, t: float) -> float:
        self._at(t)
        key = "sum:" + kind
        if key not in self._cache:
            self._cache[key] = sum(
                self.faults[i].strength() for i in self._in_force if self.faults[i].kind == kind
            )
        return self._cache[key]

    def update(self, t: float) -> None:
        """Brings the world to the faults in force at ``t`` (call once per control tick)."""
        if not self.faults:
            return
        in_force = self._at(t)
        if in_force == self._applied:
            return
        m, d = self.sim.model, self.sim.data
        moved = False
        for i in sorted(set(in_force).symmetric_difference(self._applied)):
            on = i in in_force
            if i in self._beacon_geom:
                z = self._beacon_z[i] + (_REMOVED_DZ_M if on else 0.0)
                m.geom_pos[self._beacon_geom[i], 2] = z
                moved = True
            elif i in self._mocap:
                x, y, z = self.sim.info.fault_poses[i]
                d.mocap_pos[self._mocap[i]] = (x, y, z if on else OBSTACLE_PARKING_Z_M)
                moved = True
        self._applied = in_force
        slip = self._product("track_slip", t)
        m.geom_friction[self._friction_geoms, 0] = self._friction * slip
        if moved:
            mujoco.mj_forward(m, d)

    def _set_light(self, scale: float) -> None:
        if scale == self._light_scale:
            return  # the light as it is (the model's own at scale 1)
        self._light_scale = scale
        m = self.sim.model
        m.light_ambient[self._light] = self._ambient * scale
        m.light_diffuse[self._light] = self._diffuse * scale

    def frame(self, t: float) -> FrameConditions:
        """Conditions of the frame exposed at ``t``; sets the light it is exposed under.

        The light only matters to a frame, so it is set here (dimming and flicker), not in
        :meth:`update`.
        """
        if not self.faults:
            return _NONE
        scale = self._product("lighting_dim", t)
        dropped = False
        noise_var = 0.0
        for i in self._in_force:
            f = self.faults[i]
            if f.kind == "lighting_flicker":
                scale *= 1.0 - f.strength() * float(self._rng.random())
            elif f.kind == "dropped_frames":
                dropped |= bool(self._rng.random() < f.strength())
            elif f.kind == "camera_noise_burst":
                noise_var += f.strength() ** 2
        self._set_light(scale)
        return FrameConditions(dropped=dropped, extra_noise_std=math.sqrt(noise_var))

    def extra_delay_s(self, t: float) -> float:
        """Extra serial-link delay of a result sent at ``t``."""
        if not self.faults:
            return 0
        return self._sum("latency_spike", t)

    def estimate_jumps(self, t: float) -> list[tuple[float, float]]:
        """Jumps of the on-board estimate due at ``t``: (metres to the AGV's left, yaw in rad).

        Each ``estimate_jump`` fault fires once, at the first tick of its window.
        """
        out = []
        for i in self._jumps:
            if not self._jumped[i] and i in self._at(t):
                self._jumped[i] = True
                f = self.faults[i]
                out.append((float(f.strength()), math.radians(f.jump_yaw_deg())))
        return out

    def odometry_scale(self, t: float) -> tuple[float, float]:
        """(left, right) factors on the encoder readings of the period ending at ``t``."""
        if not self.faults:
            return 1.0, 1.0
        return 1.0 + self._sum("odometry_bias", t), 1.0
