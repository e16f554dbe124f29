"""Shared helpers. MuJoCo renders headless through EGL (Mesa llvmpipe on CPU machines)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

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


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)
