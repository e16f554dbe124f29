"""Shared helpers. MuJoCo renders headless through EGL (Mesa llvmpipe on CPU machines)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
# Ray in the tests stays on the loopback interface: on Linux it swaps 127.0.0.1 for the machine's
# routable address unless this is "0" (read when ray is first imported, so set here, before any
# test imports it). No usage statistics either.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agvsim.scenario import Scenario, scenario_from_mapping

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


def manual_scenario(schedule: list[tuple[float, float, float]], **sections: Any) -> Scenario:
    """A validated manual-mode scenario with the given (t, left, right) schedule."""
    data: dict[str, Any] = {
        "name": "test",
        "mode": "manual",
        "duration_s": 5.0,
        "manual": {
            "schedule": [{"t_s": t, "left_mps": lv, "right_mps": rv} for t, lv, rv in schedule]
        },
    }
    data.update(sections)
    return scenario_from_mapping(data, "test")


def write_yaml(path: Path, data: dict[str, Any]) -> Path:
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under ``--dist loadgroup`` (``make test``), every test file runs in one worker process.

    Its module fixtures are made once, and tests that compare runs bit for bit compare them
    within one process. A long test marked ``spread`` is handed out on its own instead, and
    first, so that the rest of the suite runs beside it rather than after it.
    """
    for item in items:
        if item.get_closest_marker("spread") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
    items.sort(key=lambda item: item.get_closest_marker("spread") is None)  # stable


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


def ray_home(root: Path) -> Path:
    """A HOME for Ray's processes that keeps them off the network.

    Ray's dashboard process (started even without the dashboard, for its usage-statistics
    module) asks the cloud metadata address (169.254.169.254) which cloud it runs on unless
    ``~/ray_bootstrap_config.yaml`` names the cluster's provider; this one says ``local``.
    """
    root.mkdir(parents=True, exist_ok=True)
    (root / "ray_bootstrap_config.yaml").write_text("provider:\n  type: local\n", encoding="utf-8")
    return root


def assert_bad_input(args: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    """Runs the CLI and checks it refused the input: exit 2, one line holding every needle."""
    from agvsim.cli import main

    code = main(args)
    _, err = capsys.readouterr()
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]
