"""Packaging: the wheel carries the models and scenarios and runs outside the source tree."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from email.parser import Parser
from pathlib import Path

import pytest

from agvsim import constants
from agvsim.scenario import load_scenario, resolve_scenario_path

REPO = Path(__file__).resolve().parent.parent
# What a wheel is built from; copied so that the build never sees (or leaves) a build/ folder here.
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "agvsim", "models", "scenarios")


def _source_files(folder: str) -> set[str]:
    root = REPO / folder
    return {
        p.relative_to(root).as_posix()
        for p in root.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    }


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A wheel built from a copy of the checkout, the way `pip wheel .` builds it."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, src / name)
    out = tmp_path_factory.mktemp("dist")
    # -v: the build backend's output, warnings included (test_the_build_prints_no_warnings).
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-v", "-w", str(out), str(src)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (whl,) = out.glob("agvsim-*.whl")
    (out / "build.log").write_text(proc.stdout + proc.stderr, encoding="utf-8")
    return whl


def test_the_wheel_build_prints_no_setuptools_warnings(wheel: Path):
    # A folder of package data (scenarios/calibration) that `packages` does not list is a
    # page of BuildBackendWarning; every shipped folder is listed, with its data.
    log = (wheel.parent / "build.log").read_text(encoding="utf-8")
    warnings = [line for line in log.splitlines() if "Warning" in line]
    assert warnings == [], "\n".join(warnings)
    assert "agvsim/scenarios/calibration/paper_lens.json" in zipfile.ZipFile(wheel).namelist()


def test_editable_install_reads_the_source_tree():
    # Editing models/ or scenarios/ in the checkout is what the simulator then uses.
    assert constants.MODELS_DIR == REPO / "models"
    assert constants.SCENARIOS_DIR == REPO / "scenarios"
    assert constants.SCENE_XML.is_file()
    assert {p.name for p in constants.shipped_scenarios()} == {
        p.name for p in (REPO / "scenarios").glob("*.yaml")
    }


@pytest.mark.slow  # builds the wheel (module fixture)
def test_wheel_holds_every_model_scenario_and_module(wheel: Path):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {f"agvsim/models/{f}" for f in _source_files("models")}
    expected |= {f"agvsim/scenarios/{f}" for f in _source_files("scenarios")}
    expected |= {f"agvsim/{f}" for f in _source_files("agvsim")}
    assert "agvsim/models/corridor/scene.xml" in expected
    assert "agvsim/scenarios/paper_corridor.yaml" in expected
    assert sorted(expected - names) == []


@pytest.mark.slow  # the wheel
def test_wheel_metadata_declares_licence_and_dependencies(wheel: Path):
    with zipfile.ZipFile(wheel) as zf:
        (meta_name,) = [n for n in zf.namelist() if n.endswith(".dist-info/METADATA")]
        meta = Parser().parsestr(zf.read(meta_name).decode())
        licence = zf.read(meta_name.replace("METADATA", "licenses/LICENSE")).decode()
    assert meta["License-Expression"] == "Apache-2.0"
    assert "Apache License" in licence and "Version 2.0, January 2004" in licence
    assert "END OF TERMS AND CONDITIONS" in licence
    requires = {
        r.split(";")[0].split("<")[0].split(">")[0].split("=")[0].strip(): r
        for r in meta.get_all("Requires-Dist")
        if "extra ==" not in r
    }
    assert "scipy" in requires  # imported directly (the lens calibration fit)
    # A minor is an API break for rerun-sdk; MuJoCo's determinism holds for one minor.
    assert "<0.42" in requires["rerun-sdk"]
    assert "<4.1" in requires["mujoco"]


def test_bare_scenario_name_falls_back_to_the_shipped_copy(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_scenario_path("paper_corridor.yaml") == REPO / "scenarios/paper_corridor.yaml"
    assert load_scenario("l_turn.yaml").name == load_scenario(REPO / "scenarios/l_turn.yaml").name
    # A file of that name in the working directory comes first; paths are never redirected.
    (tmp_path / "l_turn.yaml").write_text("name: mine\n", encoding="utf-8")
    assert resolve_scenario_path("l_turn.yaml") == Path("l_turn.yaml")
    assert resolve_scenario_path("sub/paper_corridor.yaml") == Path("sub/paper_corridor.yaml")
    assert resolve_scenario_path("missing.yaml") == Path("missing.yaml")


def _site_packages(prefix: Path) -> Path:
    purelib = sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)})
    return Path(purelib)


@pytest.mark.slow  # the wheel in a fresh venv
def test_wheel_installed_in_a_fresh_venv_runs_from_another_directory(wheel: Path, tmp_path: Path):
    """The wheel alone provides agvsim, its models and scenarios (no path leads to the checkout).

    Its dependencies are the project venv's, reached through a .pth file (``pip check`` proves
    they meet the wheel's requirements); ``AGVSIM_WHEEL_TEST_DEPS=index`` installs them from the
    package index instead (~300 MB; 35 s here with a warm pip cache).
    """
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    py = env_dir / "bin" / "python"
    site = _site_packages(env_dir)
    pip = [sys.executable, "-m", "pip", "--python", str(py)]
    if os.environ.get("AGVSIM_WHEEL_TEST_DEPS") == "index":
        install = [*pip, "install", "-q", str(wheel)]
    else:
        (site / "zz_project_deps.pth").write_text(
            "\n".join(p for p in sys.path if p.endswith("site-packages")) + "\n", encoding="utf-8"
        )
        install = [*pip, "install", "-q", "--no-deps", str(wheel)]
    proc = subprocess.run(install, capture_output=True, timeout=900)
    assert proc.returncode == 0, proc.stderr.decode()

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["MUJOCO_GL"] = "egl"

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            list(args), cwd=work, env=env, capture_output=True, text=True, timeout=300
        )

    agvsim = str(env_dir / "bin" / "agvsim")
    shipped = site / "agvsim" / "scenarios" / "l_turn.yaml"
    proc = run(agvsim, "validate", str(shipped), "paper_corridor.yaml")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count(": ok") == 2

    proc = run(
        agvsim,
        "run",
        "paper_corridor.yaml",
        "--sensor",
        "analytic",
        "--set",
        "duration_s=1",
        "--out",
        "out",
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((work / "out" / "summary.json").read_text())
    assert summary["sensor"] == "analytic"
    assert summary["sim_time_s"] == pytest.approx(1.0, abs=0.05)
    assert summary["distance_m"] > 0.2

    code = (
        "import agvsim, agvsim.constants as c\n"
        "from agvsim.scenario import load_scenario\n"
        "print(agvsim.__file__)\n"
        "print(c.MODELS_DIR)\n"
        "for p in c.shipped_scenarios(): print(p.name, load_scenario(p).name)\n"
    )
    proc = run(str(py), "-c", code)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert Path(lines[0]).is_relative_to(site) and Path(lines[1]) == site / "agvsim" / "models"
    loaded = {line.split()[0] for line in lines[2:]}
    assert loaded == {p.name for p in (REPO / "scenarios").glob("*.yaml")}
    assert str(REPO) not in proc.stdout

    # The reused dependencies satisfy what the wheel declares (other packages' gaps are not ours).
    proc = subprocess.run([*pip, "check"], capture_output=True, text=True, timeout=120)
    assert not [line for line in proc.stdout.splitlines() if line.startswith("agvsim ")], (
        proc.stdout
    )
