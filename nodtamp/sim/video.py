"""Animations of executions: a controller callback that renders a viewing camera and writes a GIF."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

from nodtamp.errors import InvalidInputError

__all__ = ["GifRecorder"]


class GifRecorder:
    """Render the backend's world every ``1 / fps`` simulated seconds while it executes.

    Args:
        backend: a ``PyBulletBackend``; the recorder registers on its controller's callbacks.
        fps: frames per simulated second (the GIF plays in real time).
        width, height: pixels; eye / target: the viewing camera (world frame, metres; the default looks
            from the robot's right side, into the side-opening cabinet).
    """

    def __init__(
        self,
        backend: Any,
        fps: float = 10.0,
        width: int = 360,
        height: int = 270,
        eye: tuple[float, float, float] = (0.45, -1.05, 0.7),
        target: tuple[float, float, float] = (0.5, 0.0, 0.05),
    ):
        if fps <= 0:
            raise InvalidInputError("fps", fps, "frames per second > 0")
        self.backend = backend
        self.period_s = 1.0 / fps
        self.fps = fps
        self.size = (int(width), int(height))
        c = backend.client
        self.view = p.computeViewMatrix(list(eye), list(target), [0.0, 0.0, 1.0], physicsClientId=c)
        self.proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 5.0, physicsClientId=c)
        self.frames: list[np.ndarray] = []
        self._next_s = -1.0
        self.backend.controller.callbacks.append(self._on_step)
        self.capture()

    def capture(self) -> None:
        w, h = self.size
        img = p.getCameraImage(
            w, h, self.view, self.proj, renderer=p.ER_TINY_RENDERER, physicsClientId=self.backend.client
        )[2]
        self.frames.append(np.asarray(img, dtype=np.uint8).reshape(h, w, 4)[..., :3].copy())

    def _on_step(self, info: Any) -> None:
        if info.time_s >= self._next_s:
            self.capture()
            self._next_s = info.time_s + self.period_s

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Stop recording and write the GIF (one frame per ``1 / fps`` s); returns the path."""
        import imageio.v2 as imageio

        if self._on_step in self.backend.controller.callbacks:
            self.backend.controller.callbacks.remove(self._on_step)
        self.capture()
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        imageio.mimsave(out, self.frames, duration=self.period_s, loop=0)
        return out
