"""Bad input ends with exit code 2 and one line naming the file and the field, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from agvsim.cli import main

from .conftest import assert_bad_input, write_yaml

MANUAL = {"mode": "manual", "manual": {"schedule": [{"t_s": 0, "left_mps": 0.1, "right_mps": 0.1}]}}


def _run_cli(args, capsys) -> tuple[int, str]:
    code = main(args)
    _, err = capsys.readouterr()
    return code, err


CASES = {
    "unknown key": ({**MANUAL, "control": {"K3": 1.0}}, "control.K3", "unknown key"),
    "unknown top-level key": ({**MANUAL, "colour": 1}, "colour", "unknown key"),
    "wrong type": ({**MANUAL, "control": {"K1": "fast"}}, "control.K1", "number"),
    "out of range": ({**MANUAL, "camera": {"height_m": -1}}, "camera.height_m", "got -1; expected"),
    "out of range nested list": (
        {"mode": "manual", "manual": {"schedule": [{"t_s": -1, "left_mps": 0, "right_mps": 0}]}},
        "manual.schedule[0].t_s",
        "expected a number ",
    ),
    "bad enum": (
        {**MANUAL, "camera": {"lens_model": "pinhole"}},
        "camera.lens_model",
        "equidistant",
    ),
    "bad render mode": ({**MANUAL, "camera": {"render": "half"}}, "camera.render", "zone"),
    "zone margin out of range": (
        {**MANUAL, "camera": {"zone_margin_deg": -1}},
        "camera.zone_margin_deg",
        "expected a number ",
    ),
    "camera period not a multiple of the physics step": (
        {**MANUAL, "camera": {"frame_rate_hz": 30}},
        "camera.frame_rate_hz",
        "multiple",
    ),
    "control period not a multiple of the physics step": (
        {**MANUAL, "timing": {"control_period_s": 0.005}},
        "timing.control_period_s",
        "multiple",
    ),
    "path outside the corridor": (
        {**MANUAL, "corridor": {"path": {"waypoints_m": [[0, 0], [10, 2.0]]}}},
        "corridor.path.waypoints_m[1]",
        "outside the corridor",
    ),
    "landmarks outside the corridor": (
        {**MANUAL, "landmarks": {"lateral_offset_m": 1.5}},
        "landmarks",
        "outside the corridor",
    ),
    "landmarks above the ceiling": (
        {**MANUAL, "landmarks": {"mounting_height_m": 3.5}},
        "landmarks.mounting_height_m",
        "ceiling",
    ),
    "start outside the corridor": (
        {**MANUAL, "agv": {"start": {"y_m": 1.1}}},
        "agv.start",
        "corridor",
    ),
    "obstacle outside the corridor": (
        {**MANUAL, "obstacles": [{"position_m": [30, 0]}]},
        "obstacles[0].position_m",
        "outside",
    ),
    "manual command beyond the track limit": (
        {"mode": "manual", "manual": {"schedule": [{"t_s": 0, "left_mps": 2, "right_mps": 0}]}},
        "manual.schedule[0].left_mps",
        "track_speed_limit_mps",
    ),
    # Found by tests/test_fuzz.py:
    "key with a line break, escaped on its one line": (
        {**MANUAL, "control": {"K1\nK2": 1.0}},
        "control['K1\\nK2']",
        "unknown key",
    ),
    "field of a wall object, without the union tag": (
        {**MANUAL, "corridor": {"interference": [{"kind": "window", "x_m": 3, "width_m": -1}]}},
        "corridor.interference[0].width_m",
        "expected a number ",
    ),
    "unknown kind of wall object": (
        {**MANUAL, "corridor": {"interference": [{"kind": "door", "x_m": 3}]}},
        "corridor.interference[0].kind",
        "expected one of",
    ),
    "obstacle too small to build": (
        {**MANUAL, "obstacles": [{"position_m": [5, 0], "size_m": [5e-324, 0.4, 0.5]}]},
        "obstacles[0].size_m[0]",
        "0.01",
    ),
    "wall object too small to build": (
        {
            **MANUAL,
            "corridor": {"interference": [{"kind": "radiator", "x_m": 3, "width_m": 5e-324}]},
        },
        "corridor.interference[0].width_m",
        "0.01",
    ),
    "obstacle where the AGV starts": (
        {**MANUAL, "obstacles": [{"position_m": [1.2, 0.4]}]},
        "obstacles[0].position_m",
        "where the AGV starts",
    ),
    "too many obstacles": (
        {**MANUAL, "obstacles": [{"position_m": [5, 0]}] * 201},
        "obstacles",
        "at most 200",
    ),
    "randomised start outside the corridor": (
        {**MANUAL, "randomisation": {"start_offset_m": 2.0}},
        "randomisation.start_offset_m",
        "outside the corridor",
    ),
    "lens coefficient that overflows": (
        {**MANUAL, "camera": {"lens_model": "kannala_brandt", "kb_coeffs": [1e308, 0, 0, 0]}},
        "camera.kb_coeffs[0]",
        "got 1e+308; expected a number ≤ 10",
    ),
    "PID coefficients that overflow": (
        {**MANUAL, "control": {"pid": {"abc": [1.7976931348623157e308, 1.9, -1e308]}}},
        "control.pid.abc[0]",
        "expected a number ≤ 1000",
    ),
    "principal point outside the image": (
        {**MANUAL, "camera": {"center_px": [1e6, 300]}},
        "camera.center_px",
        "outside the 720×576 image",
    ),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
@pytest.mark.parametrize("command", ["run", "validate"])
def test_bad_field_is_named(case, command, tmp_path, capsys):
    data, field, reason = CASES[case]
    f = write_yaml(tmp_path / "bad.yaml", data)
    args = [command, str(f)] + (["--out", str(tmp_path / "out")] if command == "run" else [])
    line = assert_bad_input(args, capsys, str(f), field, reason)
    assert line.index(str(f)) < line.index(field)
    assert not (tmp_path / "out").exists()


def test_malformed_yaml(tmp_path, capsys):
    f = tmp_path / "broken.yaml"
    f.write_text("mode: manual\ncontrol: {K1: 1\n  K2: [\n", encoding="utf-8")
    assert_bad_input(["run", str(f)], capsys, str(f), "malformed YAML", "line")


def test_yaml_nested_too_deeply_for_the_parser(tmp_path, capsys):
    # PyYAML composes recursively: this used to end in a RecursionError traceback.
    f = tmp_path / "deep.yaml"
    f.write_text("obstacles: " + "[" * 5000 + "]" * 5000, encoding="utf-8")
    assert_bad_input(["validate", str(f)], capsys, str(f), "nested too deeply")


def test_negative_zero_is_zero(tmp_path, capsys):
    # -0.0 passes ge=0 bounds but numpy refuses it as a scale (ValueError: scale < 0).
    data = {**MANUAL, "duration_s": 0.2, "perception": {"analytic": {"pixel_noise_std_px": -0.0}}}
    f = write_yaml(tmp_path / "z.yaml", data)
    args = ["run", str(f), "--sensor", "analytic", "--out", str(tmp_path / "o")]
    assert main(args) == 0, capsys.readouterr().err
    assert (tmp_path / "o" / "summary.json").exists()


@pytest.mark.parametrize(
    "content, reason",
    [("", "empty"), ("- 1\n- 2\n", "mapping"), (b"\xff\xfe\x00garbage", "text")],
    ids=["empty", "list", "binary"],
)
def test_not_a_scenario_file(content, reason, tmp_path, capsys):
    f = tmp_path / "odd.yaml"
    (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
    assert_bad_input(["validate", str(f)], capsys, str(f), reason)


def test_missing_file(tmp_path, capsys):
    f = tmp_path / "nope.yaml"
    assert_bad_input(["run", str(f)], capsys, str(f), "file not found")


def test_bad_override_names_the_field(tmp_path, capsys):
    f = write_yaml(tmp_path / "s.yaml", MANUAL)
    assert_bad_input(
        ["run", str(f), "--set", "control.K1=abc"], capsys, str(f), "--set", "control.K1"
    )
    assert_bad_input(["validate", str(f), "--set", "noequals"], capsys, "--set", "noequals")


def test_refuses_to_replace_a_directory_that_is_not_a_run(tmp_path, capsys):
    f = write_yaml(tmp_path / "s.yaml", {**MANUAL, "duration_s": 0.2})
    precious = tmp_path / "precious"
    precious.mkdir()
    (precious / "notes.txt").write_text("keep me")
    assert_bad_input(["run", str(f), "--out", str(precious)], capsys, str(precious), "--out")
    assert (precious / "notes.txt").read_text() == "keep me"


def test_navigation_without_a_sensor_is_refused(tmp_path, capsys):
    f = write_yaml(tmp_path / "auto.yaml", {"mode": "automatic"})
    args = ["run", str(f), "--sensor", "none", "--out", str(tmp_path / "o")]
    assert_bad_input(args, capsys, str(f), "--sensor")
    assert not (tmp_path / "o").exists()


FAULT_CASES = {
    "beacon fault without a beacon": (
        {"kind": "beacon_missing", "onset_s": 1, "duration_s": 1},
        "faults[0].beacon_id",
        "needs",
    ),
    "beacon that does not exist": (
        {"kind": "beacon_occluded", "onset_s": 1, "duration_s": 1, "beacon_id": 500},
        "faults[0].beacon_id",
        "no beacon 500",
    ),
    "beacon given to a fault that takes none": (
        {"kind": "track_slip", "onset_s": 1, "duration_s": 1, "beacon_id": 0},
        "faults[0].beacon_id",
        "takes no",
    ),
    "magnitude out of range": (
        {"kind": "dropped_frames", "onset_s": 1, "duration_s": 1, "magnitude": 1.5},
        "faults[0].magnitude",
        "outside [0, 1]",
    ),
    "distractor outside the corridor": (
        {
            "kind": "colour_distractor",
            "onset_s": 1,
            "duration_s": 1,
            "beacon_id": 0,
            "magnitude": 3.0,
        },
        "faults[0].magnitude",
        "outside the corridor",
    ),
    "unknown fault kind": (
        {"kind": "gremlins", "onset_s": 1, "duration_s": 1},
        "faults[0].kind",
        "beacon_occluded",
    ),
}


@pytest.mark.parametrize("name", sorted(FAULT_CASES))
def test_bad_faults_name_the_field(name, tmp_path, capsys):
    fault, field, needle = FAULT_CASES[name]
    f = write_yaml(tmp_path / "f.yaml", {**MANUAL, "faults": [fault]})
    out = tmp_path / "o"
    assert_bad_input(["run", str(f), "--out", str(out)], capsys, str(f), field, needle)
    assert not out.exists()


def test_bad_randomisation_range_names_the_field(tmp_path, capsys):
    f = write_yaml(tmp_path / "r.yaml", {**MANUAL, "randomisation": {"light_scale": [1.2, 0.5]}})
    assert_bad_input(["validate", str(f)], capsys, str(f), "randomisation.light_scale")


def test_console_entry_point_exits_2_without_traceback(tmp_path):
    f = write_yaml(tmp_path / "bad.yaml", {**MANUAL, "control": {"K1": -3}})
    proc = subprocess.run(
        [sys.executable, "-m", "agvsim", "validate", str(f)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "control.K1" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_an_obstacle_a_randomised_start_could_land_on_is_refused(tmp_path, capsys):
    data = {
        **MANUAL,
        "obstacles": [{"position_m": [1.8, 0.0]}],
        "randomisation": {"start_offset_m": 0.5},
    }
    f = write_yaml(tmp_path / "o.yaml", data)
    assert_bad_input(["validate", str(f)], capsys, str(f), "obstacles[0].position_m")
    data["randomisation"] = {}
    assert main(["validate", str(write_yaml(tmp_path / "p.yaml", data))]) == 0


def test_an_obstacle_appearing_on_the_agv_in_its_first_tick_is_refused(tmp_path, capsys):
    # Found by the fuzzer: it appeared at the first control boundary and "hit" the AGV at 0 s.
    ob = {"position_m": [0.0, 0.0], "size_m": [2.0, 1.0, 1.0], "appear_s": 0.03125}
    f = write_yaml(tmp_path / "o.yaml", {**MANUAL, "obstacles": [ob]})
    assert_bad_input(["validate", str(f)], capsys, str(f), "obstacles[0].position_m")


# --- base: a scenario built on another ------------------------------------------------------------


@pytest.mark.parametrize(
    ("base", "reason"),
    [
        ("missing.yaml", "file not found"),
        (3, "must be the file name"),
        (None, "must be the file name"),
    ],
)
def test_a_bad_base_names_the_file_and_the_field(tmp_path, capsys, base, reason):
    f = write_yaml(tmp_path / "child.yaml", {"base": base, "duration_s": 1.0})
    assert_bad_input(["validate", str(f)], capsys, str(f), "base", reason)


def test_a_base_cycle_is_refused(tmp_path, capsys):
    write_yaml(tmp_path / "a.yaml", {**MANUAL, "base": "b.yaml"})
    b = write_yaml(tmp_path / "b.yaml", {"base": "a.yaml", "duration_s": 1.0})
    assert_bad_input(["validate", str(tmp_path / "a.yaml")], capsys, "base", "cycle")
    assert_bad_input(["validate", str(b)], capsys, "base", "cycle")


def test_an_unknown_key_in_a_base_is_refused(tmp_path, capsys):
    write_yaml(tmp_path / "parent.yaml", {**MANUAL, "control": {"K3": 1.0}})
    f = write_yaml(tmp_path / "child.yaml", {"base": "parent.yaml", "duration_s": 1.0})
    assert_bad_input(["validate", str(f)], capsys, "control.K3", "unknown key")


def test_a_value_outside_a_union_names_the_field_alone(tmp_path, capsys):
    # perception.effective_gauge_m is a number or auto: pydantic tags the error with the member.
    f = write_yaml(tmp_path / "s.yaml", {**MANUAL, "perception": {"effective_gauge_m": 15}})
    line = assert_bad_input(["validate", str(f)], capsys, str(f), "perception.effective_gauge_m:")
    assert "constrained" not in line
