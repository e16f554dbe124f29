"""Makes the two pictures of the README and the docs' home page, with the project's own commands.

- ``docs/images/trajectory.png``: the ``trajectory.png`` of ``make run`` (``agvsim run
  scenarios/paper_corridor.yaml``, the rendered camera);
- ``docs/images/fisheye.png``: one frame of ``agvsim run ... --video`` (the fish-eye stream with
  the tracker's overlay: particles, candidates, tracked beacons, ground truth), at ``--time``.

Usage: ``MUJOCO_GL=egl python scripts/readme_figures.py [--time 3.0]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import av

from agvsim.cli import main as agvsim

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "paper_corridor.yaml"


def video_frame(video: Path, t_s: float, out: Path) -> None:
    """Writes the first frame of ``video`` at or after ``t_s`` to ``out`` (PNG)."""
    with av.open(str(video)) as container:
        for frame in container.decode(video=0):
            if frame.time is not None and frame.time >= t_s - 1e-9:
                frame.to_image().save(out)
                return
    raise SystemExit(f"{video}: no frame at or after {t_s} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time", type=float, default=3.0, help="time of the fish-eye frame (s)")
    parser.add_argument("--out", default=str(ROOT / "docs" / "images"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        run, video = Path(tmp) / "run", Path(tmp) / "video"
        if agvsim(["run", str(SCENARIO), "--out", str(run)]) != 0:
            sys.exit("agvsim run failed")
        shutil.copyfile(run / "trajectory.png", out / "trajectory.png")
        duration = f"duration_s={args.time + 0.5:g}"
        if agvsim(["run", str(SCENARIO), "--video", "--set", duration, "--out", str(video)]) != 0:
            sys.exit("agvsim run --video failed")
        video_frame(video / "fisheye.mp4", args.time, out / "fisheye.png")
    print(f"wrote {out / 'trajectory.png'} and {out / 'fisheye.png'}")


if __name__ == "__main__":
    main()
