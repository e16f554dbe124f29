"""``agvsim budget``: the configurations, its outputs, and bad input."""

from __future__ import annotations

import csv

from agvsim.cli import main
from agvsim.scenario import load_scenario
from agvsim.tools import budget

from .conftest import SCENARIOS

REALISTIC = SCENARIOS / "paper_realistic.yaml"


def test_configurations_turn_one_source_on_at_a_time():
    sc = load_scenario(REALISTIC)
    labels = [label for label, _ in budget.configurations(sc, "rendered")]
    assert labels == [
        "none",
        "mount",
        "mast",
        "floor",
        "survey",
        "drive",
        "intrinsics",
        "image",
        "all",
    ]
    analytic = dict(budget.configurations(sc, "analytic"))
    assert "image" not in analytic
    ideal = analytic["none"]
    assert not ideal.reality.active and ideal.camera.mount_roll_deg == 0.0
    assert ideal.camera == load_scenario(SCENARIOS / "paper_corridor.yaml").camera
    survey = analytic["survey"]
    assert survey.reality.survey == sc.reality.survey
    assert survey.reality.floor == ideal.reality.floor and survey.camera == ideal.camera
    assert analytic["all"] == sc


def test_friction_patches_are_a_source():
    sc = load_scenario(REALISTIC, ["reality.friction.drawn_count=4"])
    configs = dict(budget.configurations(sc, "analytic"))
    assert "friction" in configs and not configs["none"].reality.friction.active
    assert configs["friction"].reality.friction == sc.reality.friction
    assert configs["friction"].reality.floor == configs["none"].reality.floor
    lens = load_scenario(REALISTIC, ["reality.lens_kb_coeffs=[0.01, 0, 0, 0]"])
    assert "lens" in dict(budget.configurations(lens, "analytic"))  # both sensors see it


def test_budget_writes_its_table_and_plot(tmp_path, capsys):
    out = tmp_path / "budget"
    code = main(
        [
            "budget",
            str(REALISTIC),
            "--seeds",
            "1",
            "--workers",
            "1",
            "--out",
            str(out),
            "--set",
            "duration_s=6",
            "--set",
            "reality.floor.flatness_mm_per_m=0",
            "--set",
            "reality.mast={}",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "left out, as it needs --sensor rendered: image (reality.image)" in text
    rows = list(csv.DictReader(open(out / "budget.csv", encoding="utf-8")))
    assert [r["source"] for r in rows] == ["none", "mount", "survey", "drive", "intrinsics", "all"]
    assert all(float(r["cross_track_rms_after_5s_m"]) >= 0 for r in rows)
    md = (out / "budget.md").read_text(encoding="utf-8")
    assert "| mount |" in md and "(they need --sensor rendered): image" in md
    assert (out / "tornado.png").stat().st_size > 10_000


def test_bad_budget_input_is_one_line_and_no_output(tmp_path, capsys):
    out = tmp_path / "budget"
    assert main(["budget", str(REALISTIC), "--seeds", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--seeds" in err
    assert (
        main(
            ["budget", str(REALISTIC), "--out", str(out), "--set", "reality.survey.height_std_m=-1"]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "reality.survey.height_std_m" in err
    assert not out.exists()


def test_a_budget_of_a_scenario_without_a_reality_source_is_refused_naming_reality(
    tmp_path, capsys
):
    # "none" against an identical "all" says nothing: refused before any run.
    out = tmp_path / "budget"
    plain = str(REALISTIC.parent / "paper_corridor.yaml")
    assert main(["budget", plain, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"agvsim: {plain}: reality: turns on no source of the reality gap")
    # Only the image's source, on the analytic sensor, is the same: nothing to compare.
    image_only = ["--set", "reality.image.exposure_ms=10"]
    assert main(["budget", plain, "--out", str(out), *image_only]) == 2
    err = capsys.readouterr().err.strip()
    assert ": reality: turns on only image, which needs --sensor rendered" in err, err
    assert not out.exists()


def test_a_batch_of_budget_runs_is_their_single_runs():
    # A worker's share runs as one batch of single runs: each row is the single run's, bit for
    # bit, whichever sources its configuration has on (worlds of different geometry included).
    scenario = load_scenario(REALISTIC, ["duration_s=6"])
    configs = budget.configurations(scenario)
    tasks = [(label, sc.model_dump(), 7 + k, "analytic") for k, (label, sc) in enumerate(configs)]
    assert len(tasks) > 3
    assert budget.run_many(tasks, threads=2) == [budget.run_one(*t) for t in tasks]
