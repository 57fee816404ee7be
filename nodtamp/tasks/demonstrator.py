"""Scripted demonstrations: record and replay the tabletop demos (ground truth lives here only).

Four demos, each one continuous recording of two skills on the DEMO instances (as in the paper: one
mug manipulated two ways, and ToolHang's two stages):

* ``mug_handle_cabinet``: ``mug_handle_pick`` + ``mug_cabinet_insert`` (pick by the handle, push into
  the side-opening cabinet);
* ``mug_rim_bin``: ``mug_rim_pick`` + ``mug_bin_place`` (pick by the rim from above, place in the bin);
* ``frame_stand``: ``frame_pick`` + ``frame_stand_insert``;
* ``tool_hang``: ``tool_pick`` + ``tool_hang`` (on the scene with the frame already in the stand).

The demonstrator plays the human: it reads ground truth (semantic frames, object poses, the object's
actual pose in the hand after grasping) to script TCP waypoints, adds human-like noise (a few mm and
about a degree on grasp and placement poses, a slow wobble of ~1 mm along free motions), and drives
the same controller a planner's plan would (the scripts are ``nodtamp.tasks.demo_scripts``). The
recording (:class:`nodtamp.tasks.recorder.DemoRecorder`) keeps only what a teleoperated robot would log,
in the format of ``nodtamp.skills.demo`` (see ``domains/tabletop/demos/README.md``). :func:`replay_demo`
re-creates the demo's recorded layout and sends the recorded TCP trajectory and gripper commands open
loop.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.backend import Outcome
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import rot_z
from nodtamp.sim.world import FIXED_CATEGORIES
from nodtamp.skills.demo import GRIPPER_FORCE_N, Demo, RecordedSteps, demo_to_steps, save_demo
from nodtamp.tasks.demo_scripts import (
    script_frame_stand,
    script_mug_handle_cabinet,
    script_mug_rim_bin,
    script_tool_hang,
)
from nodtamp.tasks.mug_insertion import MugInsertion
from nodtamp.tasks.recorder import DemoRecorder
from nodtamp.tasks.scene import Scene
from nodtamp.tasks.table_clear import TableClear
from nodtamp.tasks.task import make_scene_backend
from nodtamp.tasks.tool_hang import ToolHang

__all__ = ["DEMOS", "DemoSpec", "camera_meta", "record_demo", "record_demos", "replay_demo"]


# ----------------------------------------------------------------------------------------------- records


@dataclass(frozen=True)
class DemoSpec:
    """How to record one demo: its scene factory (seed -> Scene), script and skill labels; ``horizons``:
    (skill name, rows) for skills whose label sets the rows segmentation keeps (see
    :func:`nodtamp.skills.segment_demo`)."""

    name: str
    make_scene: Callable[[int], Scene]
    script: Callable[[Any, Scene, np.random.Generator, float], Outcome]
    skills: tuple[tuple[str, str, tuple[str, ...]], ...]  # (skill name, mode, objects)
    horizons: tuple[tuple[str, int], ...] = ()


# ----------------------------------------------------------------------------------------------- scenes


def _mug_insertion_scene(seed: int) -> Scene:
    return MugInsertion().make_scene(seed, split="demo")


def _mug_bin_scene(seed: int) -> Scene:
    """One mug and one bin: the TableClear demo layout without the second pair."""
    full = TableClear().make_scene(seed, split="demo")
    objs = (
        dataclasses.replace(full.object("mug_0"), name="mug"),
        dataclasses.replace(full.object("bin_0"), name="bin"),
    )
    return Scene(
        "TableClear",
        full.seed,
        objs,
        (("in", "mug", "bin"),),
        full.settle_s,
        {**full.meta, "derived_from": "TableClear demo layout, mug_0 and bin_0"},
    )


def _frame_scene(seed: int) -> Scene:
    sc = ToolHang().make_scene(seed, split="demo")
    return dataclasses.replace(sc, goal=(("in", "frame", "stand"),), meta={**sc.meta, "stage": "frame"})


def _tool_scene(seed: int) -> Scene:
    task = ToolHang()
    return task.assembled_scene(task.make_scene(seed, split="demo"))


DEMOS: dict[str, DemoSpec] = {
    "mug_handle_cabinet": DemoSpec(
        "mug_handle_cabinet",
        _mug_insertion_scene,
        script_mug_handle_cabinet,
        (
            ("mug_handle_pick", "hand-object", ("mug",)),
            ("mug_cabinet_insert", "object-object", ("mug", "cabinet")),
        ),
    ),
    "mug_rim_bin": DemoSpec(
        "mug_rim_bin",
        _mug_bin_scene,
        script_mug_rim_bin,
        (("mug_rim_pick", "hand-object", ("mug",)), ("mug_bin_place", "object-object", ("mug", "bin"))),
    ),
    "frame_stand": DemoSpec(
        "frame_stand",
        _frame_scene,
        script_frame_stand,
        (
            ("frame_pick", "hand-object", ("frame",)),
            ("frame_stand_insert", "object-object", ("frame", "stand")),
        ),
    ),
    "tool_hang": DemoSpec(
        "tool_hang",
        _tool_scene,
        script_tool_hang,
        (("tool_pick", "hand-object", ("tool",)), ("tool_hang", "object-object", ("tool", "frame"))),
        # The ring is threaded over the hook's tip from about 140 rows (7 s) before its release. The default
        # 20 rows keep only its last drop onto the arm and leave the threading to the motion planner, whose
        # conservative collision models cannot pass the 3-6 mm the ring has around the tip (measured on
        # ToolHang trials planned with 20 rows: the ring stuck on the tip, 30 mm short of the hook point).
        horizons=(("tool_hang", 150),),
    ),
}


# ----------------------------------------------------------------------------------------------- record


def _skill_labels(spec: DemoSpec, steps: RecordedSteps) -> tuple[dict[str, Any], ...]:
    closed = steps.gripper_closed
    switches = np.flatnonzero(closed[1:] != closed[:-1]) + 1
    if len(switches) < 2:
        raise RuntimeError(
            f"demo {spec.name!r}: expected a close and an open command, got switches {switches}"
        )
    close_i, open_i = int(switches[0]), int(switches[1])
    (n0, m0, o0), (n1, m1, o1) = spec.skills
    labels = (
        {"name": n0, "mode": m0, "objects": list(o0), "start": 0, "end": close_i},
        {"name": n1, "mode": m1, "objects": list(o1), "start": close_i, "end": open_i},
    )
    horizons = dict(spec.horizons)
    return tuple({**d, "horizon": horizons[d["name"]]} if d["name"] in horizons else d for d in labels)


def record_demo(
    name: str,
    seed: int = 0,
    *,
    noise: float = 1.0,
    n_points: int = 2000,
    gui: bool = False,
    mesh_cache_dir: str | os.PathLike[str] | None = None,
) -> Demo:
    """Record demo ``name`` (a ``DEMOS`` key) on its demo scene for ``seed``.

    ``noise`` scales the demonstrator's human-like noise (0: exact waypoints). Raises RuntimeError when
    the scripted demonstration does not reach its goal (the demo would be useless).
    """
    if name not in DEMOS:
        raise UnknownNameError("demo", name, DEMOS)
    spec = DEMOS[name]
    scene = spec.make_scene(seed)
    backend = make_scene_backend(scene, gui=gui, mesh_cache_dir=mesh_cache_dir)
    try:
        settled = scene.with_poses(backend.world.object_poses())
        recorder = DemoRecorder(backend, n_points=n_points, rng=seed)
        recorder.start()
        rng = np.random.default_rng([seed, 7])
        outcome = spec.script(backend, settled, rng, noise)
        steps = recorder.stop()
    finally:
        backend.close()
    if not outcome.success:
        raise RuntimeError(
            f"demo {name!r} (seed {seed}) did not reach its goal: {outcome.messages} "
            f"{outcome.info.get('goal')}"
        )
    meta = {
        "seed": seed,
        "noise_scale": noise,
        "cameras": camera_meta(backend),
        "recording_goal": outcome.info.get("goal"),
        "physics_time_step_s": backend.world.time_step,
    }
    return Demo(
        name, _skill_labels(spec, steps), settled.to_dict(), steps, backend.controller.control_hz, GRIPPER_FORCE_N, meta
    )


def record_demos(
    out_dir: str | os.PathLike[str] = "domains/tabletop/demos",
    seed: int = 0,
    names: Sequence[str] | None = None,
    **kwargs: Any,
) -> list[Path]:
    """Record every demo (or ``names``) with ``seed`` and write ``<out_dir>/<demo>.npz`` + ``.json``;
    returns the written paths. The CLI's ``nodtamp record-demos`` calls this."""
    paths: list[Path] = []
    for name in names or list(DEMOS):
        demo = record_demo(name, seed, **kwargs)
        paths += list(save_demo(demo, out_dir))
    return paths


def camera_meta(backend: Any) -> list[dict[str, Any]]:
    """The backend's cameras as JSON (name, size, intrinsics K, pose T_world_camera, clip planes), for a
    demo's metadata."""
    return [
        {
            "name": c.name,
            "width": c.width,
            "height": c.height,
            "K": c.K.tolist(),
            "T_world_camera": c.T_world_camera.tolist(),
            "near": c.near,
            "far": c.far,
        }
        for c in backend.cameras
    ]


# ----------------------------------------------------------------------------------------------- replay


def replay_demo(
    demo: Demo,
    seed: int = 0,
    *,
    layout_noise_m: float = 0.0005,
    layout_noise_rad: float = 0.004,
    gui: bool = False,
    mesh_cache_dir: str | os.PathLike[str] | None = None,
) -> Outcome:
    """Replay ``demo`` open loop on its recorded layout and judge its goal.

    ``seed`` > 0 perturbs each dynamic object's initial pose by Gaussian noise (``layout_noise_m`` per
    horizontal axis, ``layout_noise_rad`` in yaw) -- PyBullet itself is deterministic, so this is the
    trial-to-trial variation; seed 0 replays the exact layout.
    """
    if layout_noise_m < 0 or layout_noise_rad < 0:
        raise InvalidInputError(
            "layout noise", (layout_noise_m, layout_noise_rad), "non-negative noise levels"
        )
    scene = Scene.from_dict(demo.scene)
    if seed > 0:
        rng = np.random.default_rng(seed)
        poses = {}
        for o in scene.objects:
            if o.category in FIXED_CATEGORIES or o.fixed:
                continue
            T = o.T_world_obj.copy()
            T[:2, 3] += rng.normal(0.0, layout_noise_m, 2)
            T[:3, :3] = rot_z(rng.normal(0.0, layout_noise_rad)) @ T[:3, :3]
            poses[o.name] = T
        scene = scene.with_poses(poses)
    backend = make_scene_backend(scene, gui=gui, mesh_cache_dir=mesh_cache_dir)
    try:
        backend.robot.reset(demo.steps.joint_targets[0], float(demo.steps.gripper_width[0]))
        backend.controller.sync()
        return backend.execute(demo_to_steps(demo))
    finally:
        backend.close()
