"""GIF recording of an execution (real PyBullet rendering)."""

from __future__ import annotations

import imageio.v2 as imageio
import pytest

from nodtamp.backend import GripperCommand
from nodtamp.errors import InvalidInputError
from nodtamp.sim import PyBulletBackend
from nodtamp.sim.video import GifRecorder


def test_gif_has_a_frame_per_period(tmp_path):
    with PyBulletBackend() as b:
        rec = GifRecorder(b, fps=10, width=64, height=48)
        b.execute([GripperCommand(True, 40.0, 1.0)], settle_s=0.0)
        path = rec.save(tmp_path / "x.gif")
        assert rec._on_step not in b.controller.callbacks  # recording stopped
    # 1 s of simulated time at 10 fps, plus the first and last frames (the GIF writer may merge
    # identical consecutive frames of this still scene, so count what was rendered).
    assert 10 <= len(rec.frames) <= 13
    frames = imageio.mimread(path)
    assert frames[0].shape[:2] == (48, 64)
    with pytest.raises(InvalidInputError, match="fps"):
        GifRecorder(None, fps=0)


def test_backend_recording_writes_the_gif_on_exit(tmp_path):
    path = tmp_path / "sub" / "run.gif"
    with PyBulletBackend() as b:
        with b.recording(path, fps=5.0) as rec:
            assert isinstance(rec, GifRecorder) and rec._on_step in b.controller.callbacks
            b.execute([GripperCommand(True, 40.0, 1.0)], settle_s=0.0)
            assert not path.exists()
        assert path.exists() and rec._on_step not in b.controller.callbacks
        assert 5 <= len(rec.frames) <= 8  # 1 s at 5 fps, plus the first and last frames
        # The GIF is written also when the execution raises.
        failed = tmp_path / "failed.gif"
        with pytest.raises(RuntimeError, match="boom"), b.recording(failed):
            raise RuntimeError("boom")
        assert failed.exists()
    assert imageio.mimread(path)[0].shape[:2] == (270, 360)
