"""Identification of the tracks' skid-steer kinematics (``agvsim identify``).

Drives the standard manoeuvres on an open floor in manual mode, on the scenario's own physics
(its floor friction, motor and timing profile), and fits the ICR-based kinematic model of
Martínez et al. (IJRR 24(10), 2005): in steady motion each tread's contact has an instantaneous
centre of rotation (ICR) fixed in the vehicle frame,

    y_ICRl = (v_x - v_l) / ω,   y_ICRr = (v_x - v_r) / ω,   x_ICR = -v_y / ω,

with v_l, v_r the track speeds, (v_x, v_y) the velocity of the body origin (the centre of the
footprint) in the body frame and ω the yaw rate. Without slip y_ICRl = -y_ICRr = B/2 (B the
track gauge, 0.48 m); skid steering moves them outwards by the ICR expansion factor
χ = (y_ICRl - y_ICRr) / B (Mandow et al., IROS 2007). The odometry's yaw rate
(v_r - v_l) / G is this model with G = y_ICRl - y_ICRr: the effective gauge. See
models/README.md for the figures of this AGV and the published ones they are checked against.

``perception.effective_gauge_m: auto`` is :func:`resolve_gauge`: the effective gauge this
identification fits for the scenario's floor (once per process and floor).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import asdict, dataclass

import numpy as np

from agvsim import constants as names
from agvsim.constants import MODELS_DIR
from agvsim.errors import InputError
from agvsim.metrics import rms
from agvsim.scenario import Scenario, scenario_from_mapping
from agvsim.timing import resolve_profile

# The standard manoeuvres: (name, left, right) track speeds in m/s. Spot turns, arcs of the
# path-following kind around 0.6 m/s (gentle to sharp, both ways) and a slow arc.
MANOEUVRES: tuple[tuple[str, float, float], ...] = (
    ("spot turn", -0.25, 0.25),
    ("spot turn fast", -0.4, 0.4),
    ("arc gentle", 0.55, 0.65),
    ("arc", 0.5, 0.7),
    ("arc", 0.4, 0.6),
    ("arc sharp", 0.3, 0.6),
    ("arc sharp", 0.2, 0.6),
    ("arc right", 0.6, 0.3),
    ("arc slow", 0.2, 0.3),
)
# The ICR expansion factor χ of small tracked and skid-steer robots on hard floors in the
# literature (models/README.md: the figures, their sources and how sure they are); the
# identified model must lie within it (tests/test_identify.py).
HARD_FLOOR_EXPANSION = (1.5, 2.5)
# A manoeuvre's settling time before it is measured (not metrics.SETTLE_S, the closed loop's):
# the drive's lag and the transient are over by then (at the default motor).
DRIVE_SETTLE_S = 2.0
# A drive slower than this to reach the manoeuvres' speeds (an acceleration limit under about
# 0.07 m/s²) is not identified: the manoeuvres would take minutes, and no such AGV follows a path.
MAX_SETTLE_S = 10.0
# The gauges the odometry accepts (perception.effective_gauge_m's bounds).
GAUGE_RANGE_M = (0.1, 10.0)


class IdentificationError(ValueError):
    """The manoeuvres give no usable fit (the drive too slow to reach them, or no turn)."""


def settle_s(scenario: Scenario, left_mps: float, right_mps: float) -> float:
    """How long a manoeuvre runs before it is measured.

    :data:`DRIVE_SETTLE_S`, or longer where the drive's acceleration limit and lag take longer to
    reach the command (+ 0.5 s).
    """
    m = scenario.agv.motor
    limit = scenario.control.track_speed_limit_mps
    top = min(max(abs(left_mps), abs(right_mps)), limit)
    return max(DRIVE_SETTLE_S, top / m.max_accel_mps2 + 5.0 * m.time_constant_s + 0.5)


IDENTIFY_MARKER_FILES = ("identify.json",)
COLUMNS = (
    "manoeuvre",
    "v_left_mps",
    "v_right_mps",
    "radius_noslip_m",
    "v_x_mps",
    "v_y_mps",
    "yaw_rate_rps",
    "yaw_rate_noslip_rps",
    "y_icr_left_m",
    "y_icr_right_m",
    "x_icr_m",
    "expansion_factor",
    "effective_gauge_m",
)


@dataclass(frozen=True)
class Manoeuvre:
    """Steady-state motion under one command, and its ICRs (body frame, m; NaN where ω ≈ 0)."""

    manoeuvre: str
    v_left_mps: float
    v_right_mps: float
    radius_noslip_m: float  # the no-slip turn radius B (v_l + v_r) / (2 (v_r - v_l)); 0 = spot
    v_x_mps: float
    v_y_mps: float
    yaw_rate_rps: float
    yaw_rate_noslip_rps: float
    y_icr_left_m: float
    y_icr_right_m: float
    x_icr_m: float
    expansion_factor: float
    effective_gauge_m: float


@dataclass(frozen=True)
class Identification:
    """The fitted model and the manoeuvres it was fitted to.

    Attributes:
        gauge_m: the track gauge B (distance between the tracks' centre lines, from the model).
        y_icr_left_m, y_icr_right_m, x_icr_m: the constant ICRs that fit the manoeuvres best
            (the mean of theirs: least squares on the positions, each manoeuvre alike).
        expansion_factor: χ = (y_icr_left_m - y_icr_right_m) / B.
        effective_gauge_m: G minimising the relative yaw-rate error of ω = (v_r - v_l) / G over
            the manoeuvres: what the odometry uses.
        yaw_rate_rms_rps: the odometry model's yaw-rate error (RMS over the manoeuvres).
        yaw_rate_max_rel: its largest relative error over the manoeuvres.
        forward_slip: 1 - v_x / ((v_l + v_r) / 2) over the arcs (mean; 0 = none).
        track_friction, profile, physics_step_s: the floor and physics it was measured on.
        manoeuvres: one row per manoeuvre.
    """

    gauge_m: float
    y_icr_left_m: float
    y_icr_right_m: float
    x_icr_m: float
    expansion_factor: float
    effective_gauge_m: float
    yaw_rate_rms_rps: float
    yaw_rate_max_rel: float
    forward_slip: float
    track_friction: float
    profile: str
    physics_step_s: float
    manoeuvres: tuple[Manoeuvre, ...]

    def to_dict(self) -> dict:
        """A JSON-ready dict (``identify.json``)."""
        d = asdict(self)
        d["manoeuvres"] = [_finite(asdict(m)) for m in self.manoeuvres]
        return _finite(d)


def _finite(d: dict) -> dict:
    """NaN → None, for JSON."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def open_floor(scenario: Scenario, friction: float | None = None) -> Scenario:
    """The scenario's AGV and physics on an open floor with room to turn.

    No walls near, no obstacles, faults or wall objects; manual mode (the commands come from
    here). The floor is the nominal flat one: the reality gap's sources (``reality``: a rough
    floor, a compliant mast, the drive's dead band) are left off, as when an odometry is
    calibrated on a test floor.
    """
    data = scenario.model_dump()
    data.pop("reality", None)
    data["mode"] = "manual"
    data["corridor"].update(length_m=100.0, width_m=40.0, interference=[])
    data["obstacles"] = []
    data["faults"] = []
    data["agv"]["start"] = {"x_m": 50.0, "y_m": 0.0, "yaw_deg": 0.0}
    if friction is not None:
        data["agv"]["track_friction"] = friction
    return scenario_from_mapping(data, "agvsim identify")


def measure(
    scenario: Scenario, left_mps: float, right_mps: float, seconds: float
) -> tuple[float, float, float]:
    """Mean body-frame (v_x, v_y) and yaw rate over ``seconds`` after :func:`settle_s`."""
    from agvsim.plant.sim import Simulation

    settle = settle_s(scenario, left_mps, right_mps)
    if settle > MAX_SETTLE_S:
        raise IdentificationError(
            f"the drive needs {settle:.3g} s to reach {max(abs(left_mps), abs(right_mps)):g} m/s "
            f"(agv.motor), more than {MAX_SETTLE_S:g} s"
        )
    sim = Simulation(scenario, np.random.default_rng(0))  # the physics draws nothing
    m, d = sim.model, sim.data
    dof = m.jnt_dofadr[m.joint(names.AGV_FREEJOINT).id]
    period = scenario.timing.control_period_s
    for _ in range(round(settle / period)):
        sim.step(left_mps, right_mps)
    n = round(seconds / period)
    yaw0 = sim.state().yaw_rad
    yaws, vx, vy = [yaw0], 0.0, 0.0
    for _ in range(n):
        sim.step(left_mps, right_mps)
        yaw = sim.state().yaw_rad
        yaws.append(yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        # The free joint's linear velocity: the body origin's, in the world frame.
        wx, wy = float(d.qvel[dof]), float(d.qvel[dof + 1])
        vx += c * wx + s * wy
        vy += -s * wx + c * wy
    turned = float(np.unwrap(yaws)[-1] - yaws[0])
    return vx / n, vy / n, turned / (n * period)


def track_gauge_m(scenario: Scenario) -> float:
    """The distance between the tracks' centre lines in the model (m)."""
    from agvsim.plant.world import build_model

    model, _ = build_model(scenario)
    return float(
        model.geom(names.TRACK_LEFT_GEOM).pos[1] - model.geom(names.TRACK_RIGHT_GEOM).pos[1]
    )


def identify(
    scenario: Scenario,
    manoeuvres: tuple[tuple[str, float, float], ...] = MANOEUVRES,
    seconds: float = 8.0,
    friction: float | None = None,
) -> Identification:
    """Drives ``manoeuvres`` on the scenario's physics and fits the ICR model.

    Args:
        scenario: a validated scenario; its AGV, floor friction and timing are used (an
            ``auto`` profile resolves as for physics alone: ``fast`` where it fits).
        manoeuvres: (name, left, right) track-speed commands, m/s.
        seconds: how long each is measured, after :data:`DRIVE_SETTLE_S`.
        friction: the floor's friction instead of ``agv.track_friction``.

    Returns:
        the fit and the table. Deterministic: the same scenario gives the same numbers.
    """
    floor = resolve_profile(open_floor(scenario, friction), None)
    gauge = track_gauge_m(floor)
    rows = []
    for name, left, right in manoeuvres:
        v_x, v_y, w = measure(floor, left, right, seconds)
        dv = right - left
        turning = abs(w) > 1e-6
        y_l = (v_x - left) / w if turning else math.nan
        y_r = (v_x - right) / w if turning else math.nan
        radius = gauge * (left + right) / (2.0 * dv) if dv else math.inf
        row = Manoeuvre(
            manoeuvre=name,
            v_left_mps=left,
            v_right_mps=right,
            radius_noslip_m=radius,
            v_x_mps=v_x,
            v_y_mps=v_y,
            yaw_rate_rps=w,
            yaw_rate_noslip_rps=dv / gauge,
            y_icr_left_m=y_l,
            y_icr_right_m=y_r,
            x_icr_m=-v_y / w if turning else math.nan,
            expansion_factor=(y_l - y_r) / gauge if turning else math.nan,
            effective_gauge_m=dv / w if turning else math.nan,
        )
        rows.append(row)
    turns = [r for r in rows if abs(r.yaw_rate_rps) > 1e-6]
    if not turns:
        raise IdentificationError("no manoeuvre turned the AGV")
    w = np.array([r.yaw_rate_rps for r in turns])
    dv = np.array([r.v_right_mps - r.v_left_mps for r in turns])
    # Each manoeuvre counts alike (a spot turn's large yaw rate would outweigh the gentle arcs of
    # path following otherwise). Constant ICRs: the mean of the manoeuvres' ICRs (least squares
    # on the positions). The odometry's gauge: least squares of the relative yaw-rate error
    # 1 - (Δv / G) / ω in 1/G, over the per-manoeuvre gauges G_i = Δv_i / ω_i.
    y_l = float(np.mean([r.y_icr_left_m for r in turns]))
    y_r = float(np.mean([r.y_icr_right_m for r in turns]))
    x_icr = float(np.mean([r.x_icr_m for r in turns]))
    g_i = dv / w
    g = float(g_i @ g_i) / float(g_i.sum())
    arcs = [r for r in rows if r.v_left_mps + r.v_right_mps > 0]
    slip = [1.0 - 2.0 * r.v_x_mps / (r.v_left_mps + r.v_right_mps) for r in arcs]
    t = floor.timing
    return Identification(
        gauge_m=gauge,
        y_icr_left_m=y_l,
        y_icr_right_m=y_r,
        x_icr_m=x_icr,
        expansion_factor=(y_l - y_r) / gauge,
        effective_gauge_m=g,
        yaw_rate_rms_rps=float(rms(w - dv / g)),
        yaw_rate_max_rel=float(np.max(np.abs(1.0 - dv / (g * w)))),
        forward_slip=float(np.mean(slip)) if slip else 0.0,
        track_friction=floor.agv.track_friction,
        profile=t.profile,
        physics_step_s=float(t.physics_step_s),
        manoeuvres=tuple(rows),
    )


def table_text(ids: list[Identification]) -> str:
    """The identification table(s) as printed by the command (one block per floor)."""
    lines = []
    for ident in ids:
        lines += [
            f"track friction {ident.track_friction:g}, {ident.profile} profile "
            f"({ident.physics_step_s * 1e3:g} ms); gauge B = {ident.gauge_m:.3f} m",
            f"{'manoeuvre':16}{'v_l':>6}{'v_r':>6}{'ω':>9}{'ω no-slip':>10}{'y_ICRl':>8}"
            f"{'y_ICRr':>8}{'x_ICR':>8}{'χ':>6}{'G (m)':>7}",
        ]
        for r in ident.manoeuvres:
            lines.append(
                f"{r.manoeuvre:16}{r.v_left_mps:6.2f}{r.v_right_mps:6.2f}{r.yaw_rate_rps:9.4f}"
                f"{r.yaw_rate_noslip_rps:10.4f}{r.y_icr_left_m:8.3f}{r.y_icr_right_m:8.3f}"
                f"{r.x_icr_m:8.3f}{r.expansion_factor:6.2f}{r.effective_gauge_m:7.3f}"
            )
        lines.append(
            f"fit: y_ICRl {ident.y_icr_left_m:+.3f} m, y_ICRr {ident.y_icr_right_m:+.3f} m, "
            f"x_ICR {ident.x_icr_m:+.3f} m, χ = {ident.expansion_factor:.2f}; effective gauge "
            f"G = {ident.effective_gauge_m:.3f} m (yaw rate within "
            f"{100 * ident.yaw_rate_max_rel:.0f} %, RMS {ident.yaw_rate_rms_rps:.4f} rad/s); "
            "forward slip on arcs "
            f"{100 * ident.forward_slip:.1f} %"
        )
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def write_outputs(ids: list[Identification], tmp) -> None:
    """``identify.csv``, ``identify.png`` and ``identify.json`` (last) into ``tmp``."""
    import csv

    from agvsim.viz.plotting import plot_identification

    with open(tmp / "identify.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(("track_friction", *COLUMNS))
        for ident in ids:
            for r in ident.manoeuvres:
                w.writerow((ident.track_friction, *(getattr(r, c) for c in COLUMNS)))
    plot_identification(ids, tmp / "identify.png", HARD_FLOOR_EXPANSION)
    nominal = ids[0]
    result = {
        # What the odometry can use: perception.effective_gauge_m (``auto`` computes it so).
        "effective_gauge_m": nominal.effective_gauge_m,
        "expansion_factor": nominal.expansion_factor,
        "floors": [i.to_dict() for i in ids],
    }
    (tmp / "identify.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")


# --- perception.effective_gauge_m: auto ----------------------------------------------------------


@functools.lru_cache(maxsize=32)
def _identified_gauge(key: str) -> float:
    data = json.loads(key)
    return identify(scenario_from_mapping(data, "perception.effective_gauge_m")).effective_gauge_m


# The gauges identified for the shipped scenarios' AGVs and profiles, so that a run of one does
# not spend a second identifying first (scripts/identified_gauges.py writes it; a test checks
# that identifying again gives the same numbers).
GAUGE_TABLE = MODELS_DIR / "agv" / "identified_gauges.json"


# The fields that cannot change a gauge key (a sweep's gains, a batch's seeds): gauge_key keys its
# memory of the keys it made on the rest.
_NOT_THE_GAUGE = {
    "name": True,
    "description": True,
    "seed": True,
    "duration_s": True,
    "control": {"law", "law_params", "base_speed_mps", "pid"},
}
_GAUGE_KEYS: dict[str, str] = {}
_GAUGE_KEYS_KEPT = 64  # (randomised AGVs differ every run: the memory stays small)


def gauge_key(scenario: Scenario) -> str:
    """What the identified gauge depends on, as a key.

    The AGV, its drive's limit and the physics (the rest of the scenario left at its defaults, so
    runs differing elsewhere share it). Made once per process for scenarios that differ only in
    fields it cannot depend on.
    """
    rest = scenario.model_dump_json(exclude=_NOT_THE_GAUGE)
    key = _GAUGE_KEYS.get(rest)
    if key is None:
        if len(_GAUGE_KEYS) >= _GAUGE_KEYS_KEPT:
            _GAUGE_KEYS.clear()
        key = _GAUGE_KEYS[rest] = _gauge_key(scenario)
    return key


def _gauge_key(scenario: Scenario) -> str:
    """:func:`gauge_key`, made."""
    data = open_floor(scenario).model_dump(mode="json")
    corridor = {k: data["corridor"][k] for k in ("length_m", "width_m")}
    control = {"track_speed_limit_mps": data["control"]["track_speed_limit_mps"]}
    return json.dumps(
        {
            "mode": "manual",
            "agv": data["agv"],
            "corridor": corridor,
            "control": control,
            "timing": data["timing"],
        },
        sort_keys=True,
    )


@functools.cache
def gauge_table() -> dict[str, float]:
    """:data:`GAUGE_TABLE` as key → gauge (empty if the file is missing)."""
    if not GAUGE_TABLE.is_file():
        return {}
    rows = json.loads(GAUGE_TABLE.read_text(encoding="utf-8"))["gauges"]
    return {r["key"]: float(r["effective_gauge_m"]) for r in rows}


def resolve_gauge(scenario: Scenario, source: str = "scenario") -> Scenario:
    """The scenario with ``perception.effective_gauge_m: auto`` replaced by the identified gauge.

    The gauge is looked up in :data:`GAUGE_TABLE` (the shipped scenarios' AGVs and profiles), or
    identified on the scenario's AGV, floor and timing (what it depends on), once per process
    for each: a scenario with a number is returned as it is.

    Raises:
        InputError: (naming ``source`` and the field) where no gauge can be identified, or the
            identified one lies outside the field's bounds: the scenario must give a number.
    """
    if scenario.perception.effective_gauge_m != "auto":
        return scenario
    key = gauge_key(scenario)
    try:
        gauge = gauge_table().get(key) or _identified_gauge(key)
    except IdentificationError as e:
        raise InputError(
            source,
            "perception.effective_gauge_m",
            f"auto cannot identify a gauge: {e}; give it in m",
        ) from None
    lo, hi = GAUGE_RANGE_M
    if not lo < gauge <= hi:
        raise InputError(
            source,
            "perception.effective_gauge_m",
            f"auto identified {gauge:.3g} m, outside ({lo:g}, {hi:g}]; give it in m",
        )
    perception = scenario.perception.model_copy(update={"effective_gauge_m": gauge})
    return scenario.model_copy(update={"perception": perception})
