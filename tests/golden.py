"""Digests of a few analytic runs, to hold speed-ups to bit for bit the same results.

Each case runs a scenario with the analytic sensor and reduces it to the SHA-256 of its
``trajectory.csv`` and ``frames.csv`` rows (the CSV cells exactly as written) and of its
``summary.json`` less the wall-clock fields. ``tests/data/golden_runs.json`` holds the digests of
the code they were generated from (08adfb9, before the speed-ups of issue 27's single run);
``tests/test_golden_runs.py`` compares. Regenerate (only when
a change is meant to change results) with ``python -m tests.golden``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from agvsim.records import ColumnLog, _cell
from agvsim.scenario import load_scenario
from agvsim.tools.runner import run_scenario

ROOT = Path(__file__).resolve().parent.parent
GOLDEN = Path(__file__).resolve().parent / "data" / "golden_runs.json"
# Fields of summary.json that depend on the machine, not on the run.
WALL_CLOCK = ("wall_time_s", "real_time_factor", "versions")

_FAULTS = (
    "faults=[{kind: beacon_occluded, beacon_id: 5, onset_s: 2, duration_s: 3},"
    " {kind: dropped_frames, magnitude: 0.5, onset_s: 4, duration_s: 2},"
    " {kind: latency_spike, magnitude: 0.3, onset_s: 6, duration_s: 1},"
    " {kind: track_slip, magnitude: 0.15, onset_s: 7, duration_s: 2},"
    " {kind: beacon_missing, beacon_id: 8, onset_s: 8, duration_s: 3}]"
)

# Image noise, a noise burst, a distractor, dimmed light, misses and false positives.
_NOISY = [
    "camera.effects.noise_std=3",
    "perception.analytic.miss_probability=0.05",
    "perception.analytic.false_positives_per_frame=0.5",
    "faults=[{kind: camera_noise_burst, magnitude: 25, onset_s: 3, duration_s: 2},"
    " {kind: colour_distractor, beacon_id: 5, magnitude: 0.3, onset_s: 5, duration_s: 4},"
    " {kind: lighting_dim, magnitude: 0.3, onset_s: 9, duration_s: 2},"
    " {kind: estimate_jump, magnitude: 0.3, yaw_deg: 10, onset_s: 11, duration_s: 1}]",
]

# name: (scenario file, --set overrides)
CASES: dict[str, tuple[str, list[str]]] = {
    "paper_corridor": ("paper_corridor.yaml", []),
    "paper_corridor_reference": (
        "paper_corridor.yaml",
        ["timing.profile=reference", "duration_s=12"],
    ),
    "robustness_faults": ("robustness.yaml", [_FAULTS]),
    "robustness_noisy": ("robustness.yaml", _NOISY),
    "obstacle_stop": ("obstacle_stop.yaml", ["duration_s=20"]),
    "paper_realistic": ("paper_realistic.yaml", ["duration_s=12"]),
}


def _log_digest(log: ColumnLog) -> str:
    h = hashlib.sha256()
    h.update(repr(log.columns).encode())
    for row in log.rows():
        h.update(("\x1f".join(_cell(v) for v in row) + "\n").encode())
    return h.hexdigest()


def digest(name: str) -> dict[str, str | int]:
    """The digests of one case's run."""
    path, overrides = CASES[name]
    scenario = load_scenario(ROOT / "scenarios" / path, overrides)
    result = run_scenario(scenario, sensor="analytic")
    summary = {k: v for k, v in result.summary.items() if k not in WALL_CLOCK}
    return {
        "ticks": len(result.trajectory),
        "trajectory": _log_digest(result.trajectory),
        "frames": _log_digest(result.frames),
        "summary": hashlib.sha256(json.dumps(summary, sort_keys=True).encode()).hexdigest(),
    }


if __name__ == "__main__":
    digests = {name: digest(name) for name in CASES}
    GOLDEN.write_text(json.dumps(digests, indent=2) + "\n", encoding="utf-8")
    print(json.dumps(digests, indent=2))
