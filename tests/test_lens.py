"""Tests of the fish-eye lens models in agvsim.perception.lens."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agvsim.perception.lens import LENS_MODELS, make_lens

KB_COEFFS = (0.01, -0.002, 0.0, 0.0)


def _lens(model: str, **kw):
    if model == "orthographic":
        kw.setdefault("fov_deg", 180.0)  # r = f·sin θ folds back past 90°
    if model == "kannala_brandt":
        kw.setdefault("kb_coeffs", KB_COEFFS)
    return make_lens(model, **kw)


LENSES = {m: _lens(m) for m in LENS_MODELS}
# Orthographic unprojection is ill-conditioned at exactly 90°, so its round trip stops short.
THETA_MAX = {
    m: math.radians(89.9) if m == "orthographic" else lens.half_fov_rad
    for m, lens in LENSES.items()
}


def _bearing(theta: float, phi: float) -> np.ndarray:
    return np.array(
        [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]
    )


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    # atan2 form stays accurate for tiny angles, unlike acos of the dot product.
    return math.atan2(np.linalg.norm(np.cross(a, b)), float(np.dot(a, b)))


unit = st.floats(0.0, 1.0)
phis = st.floats(-math.pi, math.pi)


@pytest.mark.parametrize("model", LENS_MODELS)
@settings(max_examples=200, deadline=None)
@given(t=unit, phi=phis, scale=st.floats(1e-3, 1e3))
def test_unproject_project_round_trip(model, t, phi, scale):
    lens = LENSES[model]
    b = _bearing(t * THETA_MAX[model], phi)
    px = lens.project(scale * b)  # bearings need not be unit
    assert px.shape == (2,) and np.all(np.isfinite(px))
    back = lens.unproject(px)
    assert back.shape == (3,)
    assert abs(np.linalg.norm(back) - 1.0) < 1e-12
    assert _angle(back, b) <= 1e-9


@pytest.mark.parametrize("model", LENS_MODELS)
@settings(max_examples=200, deadline=None)
@given(frac=unit, phi=phis)
def test_project_unproject_round_trip(model, frac, phi):
    lens = LENSES[model]
    r = frac * lens.max_radius_px
    px = np.array([lens.cx + r * math.cos(phi), lens.cy + r * math.sin(phi)])
    b = lens.unproject(px)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(lens.project(b), px, rtol=0, atol=1e-9)


@pytest.mark.parametrize("model", LENS_MODELS)
def test_batched_matches_single(model):
    lens = LENSES[model]
    rng = np.random.default_rng(1)
    theta = rng.uniform(0, THETA_MAX[model], 64)
    phi = rng.uniform(-math.pi, math.pi, 64)
    b = np.stack([_bearing(t, p) for t, p in zip(theta, phi, strict=True)])
    px = lens.project(b)
    assert px.shape == (64, 2)
    np.testing.assert_array_equal(px[5], lens.project(b[5]))
    np.testing.assert_allclose(lens.unproject(px), b, rtol=0, atol=1e-9)
    assert np.isfinite(px).all()  # every bearing imaged


@pytest.mark.parametrize(
    ("model", "formula"),
    [
        ("equidistant", lambda f, t: f * t),
        ("equisolid", lambda f, t: 2 * f * np.sin(t / 2)),
        ("stereographic", lambda f, t: 2 * f * np.tan(t / 2)),
        ("orthographic", lambda f, t: f * np.sin(t)),
        (
            "kannala_brandt",
            lambda f, t: f * (t + KB_COEFFS[0] * t**3 + KB_COEFFS[1] * t**5),
        ),
    ],
)
def test_radial_formulas(model, formula):
    lens = LENSES[model]
    theta = np.linspace(0, lens.half_fov_rad, 101)
    np.testing.assert_allclose(
        lens.theta_to_radius(theta), formula(lens.focal_px, theta), rtol=1e-13, atol=1e-12
    )
    np.testing.assert_allclose(
        lens.radius_to_theta(lens.theta_to_radius(theta)), theta, rtol=0, atol=1e-12
    )


def test_kb_zero_coeffs_is_equidistant():
    kb, eq = make_lens("kannala_brandt"), make_lens("equidistant")
    assert kb.focal_px == pytest.approx(eq.focal_px, rel=1e-15)
    r = np.linspace(0, eq.max_radius_px, 57)
    np.testing.assert_allclose(kb.radius_to_theta(r), eq.radius_to_theta(r), rtol=0, atol=1e-12)


def test_equidistant_matches_cv2_fisheye():
    lens = make_lens("equidistant")
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, math.radians(80), 500)
    phi = rng.uniform(-math.pi, math.pi, 500)
    pts = np.stack([_bearing(t, p) for t, p in zip(theta, phi, strict=True)])  # distance 1
    K = np.array([[lens.focal_px, 0, lens.cx], [0, lens.focal_px, lens.cy], [0, 0, 1.0]])
    expected, _ = cv2.fisheye.projectPoints(
        pts[:, None, :], np.zeros(3), np.zeros(3), K, np.zeros(4)
    )
    np.testing.assert_allclose(lens.project(pts), expected[:, 0, :], rtol=0, atol=1e-6)


@pytest.mark.parametrize("model", [m for m in LENS_MODELS if m != "orthographic"])
def test_past_90_degrees_projects_outside_90_circle(model):
    lens = LENSES[model]
    r90 = float(lens.theta_to_radius(math.pi / 2))
    theta = math.radians(92)
    u, v = lens.project(_bearing(theta, 0.0))  # +x, slightly behind the lens plane
    assert u - lens.cx > r90 and v == pytest.approx(lens.cy, abs=1e-9)
    u, v = lens.project(_bearing(theta, -math.pi / 2))  # -y: up in the image
    assert lens.cy - v > r90 and u == pytest.approx(lens.cx, abs=1e-9)
    assert np.isfinite(lens.project(_bearing(theta, 0.0))).all()  # imaged past 90°


@pytest.mark.parametrize("model", LENS_MODELS)
def test_default_focal_fits_circle_to_height(model):
    lens = LENSES[model]
    assert (lens.cx, lens.cy) == (360.0, 288.0) and (lens.width, lens.height) == (720, 576)
    assert lens.max_radius_px == pytest.approx(288.0, abs=1e-9)
    u, _ = lens.project(_bearing(lens.half_fov_rad, 0.0))
    assert u == pytest.approx(360.0 + 288.0, abs=1e-9)


def test_equidistant_default_focal_value():
    lens = make_lens("equidistant")
    assert lens.fov_deg == 185.0
    assert lens.focal_px == pytest.approx(288.0 / math.radians(92.5), rel=1e-12)
    assert lens.focal_px == pytest.approx(178.4, abs=0.01)


def test_explicit_focal_and_center_are_kept():
    lens = make_lens("equisolid", focal_px=150.0, center_px=(350.5, 280.0), fov_deg=170.0)
    assert (lens.focal_px, lens.cx, lens.cy) == (150.0, 350.5, 280.0)
    np.testing.assert_allclose(lens.project([0.0, 0.0, 2.0]), [350.5, 280.0])


@pytest.mark.parametrize("model", LENS_MODELS)
def test_out_of_fov_bearings_are_nan(model):
    lens = LENSES[model]
    beyond = lens.half_fov_rad + math.radians(0.5)
    b = np.array([_bearing(0.3, 1.0), _bearing(beyond, 0.7), [0, 0, -1], [0, 0, 0], [np.nan, 0, 1]])
    px = lens.project(b)
    assert np.all(np.isfinite(px[0]))
    assert np.all(np.isnan(px[1:]))
    np.testing.assert_array_equal(np.isfinite(px[:, 0]), [True, False, False, False, False])
    assert np.isnan(lens.theta_to_radius(beyond)) and np.isnan(lens.theta_to_radius(-0.1))
    # The edge is sharp: only float round-off (≪ 1e-9 rad) is tolerated past fov/2.
    edge = lens.half_fov_rad
    assert np.all(np.isfinite(lens.project(_bearing(edge, 0.2))))
    assert np.all(np.isnan(lens.project(_bearing(edge + 1e-9, 0.2))))


@pytest.mark.parametrize("model", LENS_MODELS)
def test_out_of_circle_pixels_are_nan(model):
    lens = LENSES[model]
    r_out = lens.max_radius_px + 0.5
    px = np.array(
        [[lens.cx, lens.cy], [lens.cx + r_out, lens.cy], [0.0, 0.0], [lens.cx, lens.cy - r_out]]
    )
    b = lens.unproject(px)
    np.testing.assert_allclose(b[0], [0, 0, 1])
    assert np.all(np.isnan(b[1:]))
    assert np.isnan(lens.radius_to_theta(r_out))
    r_max = lens.max_radius_px
    assert np.isfinite(lens.radius_to_theta(r_max))
    assert np.isnan(lens.radius_to_theta(r_max * (1 + 1e-9)))


def test_to_dict_is_json_ready():
    d = json.loads(json.dumps(LENSES["equidistant"].to_dict()))
    assert d == {
        "model": "equidistant",
        "focal_px": LENSES["equidistant"].focal_px,
        "center_px": [360.0, 288.0],
        "fov_deg": 185.0,
        "width": 720,
        "height": 576,
    }
    d = json.loads(json.dumps(LENSES["kannala_brandt"].to_dict()))
    assert d["model"] == "kannala_brandt" and d["kb_coeffs"] == list(KB_COEFFS)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"model": "pinhole"}, "unknown lens model"),
        ({"focal_px": 0.0}, "focal_px must be positive"),
        ({"focal_px": -100.0}, "focal_px must be positive"),
        ({"focal_px": float("nan")}, "focal_px must be finite"),
        ({"fov_deg": 0.0}, "fov_deg must be in"),
        ({"fov_deg": -10.0}, "fov_deg must be in"),
        ({"fov_deg": 360.5}, "fov_deg must be in"),
        ({"fov_deg": float("inf")}, "fov_deg must be finite"),
        ({"width": 0}, "width must be a positive integer"),
        ({"height": -576}, "height must be a positive integer"),
        ({"width": 720.5}, "width must be a positive integer"),
        ({"center_px": (1.0, 2.0, 3.0)}, "center_px"),
        ({"center_px": (float("nan"), 2.0)}, "cx must be finite"),
        ({"kb_coeffs": (0.1, 0, 0, 0)}, "only apply to the kannala_brandt"),
        ({"model": "orthographic"}, "fov_deg must be in"),  # default 185° > the 180° cap
        ({"model": "orthographic", "fov_deg": 180.5}, "fov_deg must be in"),
        ({"model": "stereographic", "fov_deg": 360.0}, "stereographic"),
        # Explicit focal, so it is the monotonicity check (not a negative default focal) that fires.
        (
            {"model": "kannala_brandt", "focal_px": 170.0, "kb_coeffs": (-0.5, 0, 0, 0)},
            "increasing",
        ),
        ({"model": "kannala_brandt", "kb_coeffs": (-0.5, 0, 0, 0)}, "increasing"),  # dips at 47°
        ({"model": "kannala_brandt", "kb_coeffs": (0, 0, 0, -0.01)}, "increasing"),  # at 77°
        ({"model": "kannala_brandt", "kb_coeffs": (0.1, 0.0)}, "4 finite coefficients"),
        ({"model": "kannala_brandt", "kb_coeffs": (0.1, 0, 0, float("nan"))}, "4 finite"),
    ],
)
def test_bad_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_lens(**kwargs)


def test_edge_valid_parameters_accepted():
    assert make_lens("orthographic", fov_deg=180.0).max_radius_px == pytest.approx(288.0)
    assert make_lens("equidistant", fov_deg=360.0).fov_deg == 360.0
    # slope 1 - 0.15θ² stays positive up to 92.5°
    kb = make_lens("kannala_brandt", kb_coeffs=(-0.05, 0, 0, 0))
    assert kb.max_radius_px == pytest.approx(288.0)


def test_bad_shapes_raise():
    lens = LENSES["equidistant"]
    with pytest.raises(ValueError):
        lens.project(np.zeros((4, 2)))
    with pytest.raises(ValueError):
        lens.unproject(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        lens.project(np.zeros((2, 2, 3)))
