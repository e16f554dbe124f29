"""``--video``: the fish-eye stream as ``fisheye.mp4`` with what perception saw drawn in."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from agvsim.loop import Loop, Tick


class FisheyeVideo:
    """Writes every camera frame (an observer of :class:`agvsim.loop.Loop`).

    Drawn in: the particles (magenta), the recogniser's candidates (yellow), the tracked beacons
    with their ids (green), the ground-truth projections (cyan crosses), and the pose estimate
    as text with its error.

    Args:
        path: the ``.mp4`` file.
        loop: the loop being run (for the frame rate and the particles).
    """

    def __init__(self, path: Path, loop: Loop) -> None:
        self.loop = loop
        lens = loop.scenario.camera
        self.size = (lens.width_px, lens.height_px)
        self.writer = cv2.VideoWriter(
            str(path),
            cv2.VideoWriter_fourcc(*"mp4v"),
            loop.scenario.camera.frame_rate_hz,
            self.size,
        )
        if not self.writer.isOpened():
            raise RuntimeError(f"cannot open a video writer for {path}")
        self.frames = 0

    def __call__(self, tick: Tick) -> None:
        """Adds the tick's frame, if it has one with an image."""
        frame = tick.frame
        if frame is None or frame.image is None:
            return
        img = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
        sensor = self.loop.sensor
        for pts in sensor.perception.particles().values():
            for u, v in np.rint(pts).astype(int):
                if 0 <= u < self.size[0] and 0 <= v < self.size[1]:
                    img[v, u] = (255, 0, 255)
        for c in frame.output.candidates:
            cv2.circle(img, (round(c.uv[0]), round(c.uv[1])), 7, (0, 255, 255), 1, cv2.LINE_AA)
        for b in frame.output.beacons:
            p = (round(b.uv[0]), round(b.uv[1]))
            cv2.circle(img, p, 10, (0, 255, 0), 1, cv2.LINE_AA)
            cv2.putText(img, str(b.id), (p[0] + 11, p[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                        (0, 255, 0), 1, cv2.LINE_AA)  # fmt: skip
        for uv in frame.truth_uv:
            if uv is not None:
                cv2.drawMarker(
                    img, (round(uv[0]), round(uv[1])), (255, 200, 0), cv2.MARKER_CROSS, 6
                )
        est = frame.output.estimate
        s = tick.state
        text = f"t = {s.t_s:6.2f} s"
        if est is not None:
            err = math.hypot(est.pose[0] - s.x_m, est.pose[1] - s.y_m)
            text += (f"  est x {est.pose[0]:6.3f} y {est.pose[1]:+6.3f} yaw "
                     f"{math.degrees(est.pose[2]):+5.1f} deg  err {err * 100:4.1f} cm")  # fmt: skip
        cv2.putText(
            img, text, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
        )
        self.writer.write(img)
        self.frames += 1

    def close(self) -> None:
        """Finishes the file."""
        self.writer.release()
