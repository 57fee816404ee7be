"""The demo file format: :class:`Demo` records, saving, loading and checking them, and their steps.

A demo is a pair ``<name>.npz`` (per-control-step arrays, :class:`RecordedSteps`, and the initial
object clouds) + ``<name>.json`` (metadata), documented in ``domains/tabletop/demos/README.md``. This
module only reads and writes that format; the scripted demonstrators that record the tabletop demos are
``nodtamp.tasks.demonstrator`` (they drive a simulator with ground truth, which nothing here knows).

The ``scene`` record a demo file carries (the recorded layout: object instances, settled poses, goal) is
ground truth for replaying and checking the recording; here it stays the plain JSON dict that
``nodtamp.tasks.Scene.to_dict`` writes and ``Scene.from_dict`` reads back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand, Step
from nodtamp.errors import DemoFormatError
from nodtamp.perception import PointCloud

__all__ = [
    "CONTROL_HZ",
    "DEMO_FORMAT_VERSION",
    "GRIPPER_FORCE_N",
    "Demo",
    "RecordedSteps",
    "demo_to_steps",
    "load_demo",
    "save_demo",
]

DEMO_FORMAT_VERSION = 1
GRIPPER_FORCE_N = 40.0
CONTROL_HZ = 20.0


# ----------------------------------------------------------------------------------------------- records


@dataclass(frozen=True, eq=False)
class RecordedSteps:
    """Per-control-step arrays (T = number of control steps + 1; row 0 is the state before the first step).

    Fields (units: metres, radians, seconds; poses are world-frame 4x4):
        time_s: (T,) simulated time.
        T_world_ee: (T, 4, 4) measured TCP pose.
        T_world_ee_command: (T, 4, 4) commanded TCP set-point.
        joint_positions: (T, 7) measured arm joints; joint_targets: (T, 7) commanded joints.
        gripper_closed: (T,) bool gripper command in force (True = close).
        gripper_width: (T,) measured distance between the finger pads.
        finger_contacts: (T, K, 2) bool: the left / right finger touches object k.
        object_contacts: (T, K, K) bool symmetric: objects i and j touch.
        table_contacts: (T, K) bool: object k touches the table.
        held_object: (T,) int index of the object attached in the simulator's grasp, -1 for none.
        T_world_obj: (T, K, 4, 4) ground-truth object poses (for analysis and checks only).
        object_names: the K object names (index order of the arrays).
        clouds: name -> initial segmented point cloud (from perception, world frame).
    """

    time_s: np.ndarray
    T_world_ee: np.ndarray
    T_world_ee_command: np.ndarray
    joint_positions: np.ndarray
    joint_targets: np.ndarray
    gripper_closed: np.ndarray
    gripper_width: np.ndarray
    finger_contacts: np.ndarray
    object_contacts: np.ndarray
    table_contacts: np.ndarray
    held_object: np.ndarray
    T_world_obj: np.ndarray
    object_names: tuple[str, ...]
    clouds: dict[str, PointCloud] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.time_s)


@dataclass(frozen=True, eq=False)
class Demo:
    """One recorded demonstration.

    Fields:
        name: demo name (file stem).
        skills: the demonstrator's skill labels, in order: dicts with ``name``, ``mode``
            (``hand-object`` / ``object-object``), ``objects`` and the control-step range ``[start, end)``.
        scene: the recorded layout (instances and settled initial poses) and the goal, GROUND TRUTH for
            replay and checks only: the JSON dict of ``nodtamp.tasks.Scene.to_dict`` (keys ``task``,
            ``seed``, ``objects``, ``goal``, ``settle_s``, ``meta``).
        steps: per-control-step arrays (see ``RecordedSteps``).
        control_hz: control rate of the rows; gripper_force_n: finger force of the close commands.
        meta: everything else (seed, noise levels, cameras, recording outcome).
    """

    name: str
    skills: tuple[dict[str, Any], ...]
    scene: Mapping[str, Any]
    steps: RecordedSteps
    control_hz: float = CONTROL_HZ
    gripper_force_n: float = GRIPPER_FORCE_N
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def clouds(self) -> dict[str, PointCloud]:
        return self.steps.clouds


# ----------------------------------------------------------------------------------------------- files

_ARRAYS = (
    "time_s",
    "T_world_ee",
    "T_world_ee_command",
    "joint_positions",
    "joint_targets",
    "gripper_closed",
    "gripper_width",
    "finger_contacts",
    "object_contacts",
    "table_contacts",
    "held_object",
    "T_world_obj",
)


def _object_categories(scene: Mapping[str, Any]) -> dict[str, str]:
    """Object name -> category of a scene record's objects, in their order."""
    return {o["name"]: o["instance"]["category"] for o in scene.get("objects", ())}


def save_demo(demo: Demo, out_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Write ``<out_dir>/<name>.npz`` (arrays) and ``<out_dir>/<name>.json`` (metadata)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    arrays = {k: getattr(demo.steps, k) for k in _ARRAYS}
    for name, cloud in demo.steps.clouds.items():
        arrays[f"cloud/{name}"] = np.asarray(cloud.points, dtype=np.float32)
    npz_path, json_path = out / f"{demo.name}.npz", out / f"{demo.name}.json"
    np.savez_compressed(npz_path, **arrays)
    meta = {
        "format_version": DEMO_FORMAT_VERSION,
        "name": demo.name,
        "skills": list(demo.skills),
        "object_names": list(demo.steps.object_names),
        "object_categories": _object_categories(demo.scene),
        "n_steps": len(demo.steps),
        "control_hz": demo.control_hz,
        "gripper_force_n": demo.gripper_force_n,
        "tcp": "Panda TCP: 0.1034 m along panda_hand z (between the fingertip pads); z approach, y closing",
        "scene": dict(demo.scene),
        **demo.meta,
    }
    json_path.write_text(json.dumps(meta, indent=1) + "\n")
    return npz_path, json_path


def load_demo(path: str | os.PathLike[str]) -> Demo:
    """Read a demo from ``<name>.npz`` or ``<name>.json`` (the other file must sit beside it)."""
    p = Path(path)
    npz_path, json_path = p.with_suffix(".npz"), p.with_suffix(".json")
    for f in (npz_path, json_path):
        if not f.exists():
            raise DemoFormatError(str(f), "file not found (a demo is a .npz + .json pair)")
    meta = json.loads(json_path.read_text())
    if meta.get("format_version") != DEMO_FORMAT_VERSION:
        raise DemoFormatError(
            str(json_path), f"format_version {meta.get('format_version')!r}, expected {DEMO_FORMAT_VERSION}"
        )
    with np.load(npz_path) as z:
        missing = [k for k in _ARRAYS if k not in z.files]
        if missing:
            raise DemoFormatError(str(npz_path), f"missing arrays {missing}")
        arrays = {k: z[k] for k in _ARRAYS}
        clouds_raw = {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith("cloud/")}
    T = len(arrays["time_s"])
    if arrays["T_world_ee"].shape != (T, 4, 4) or arrays["gripper_closed"].shape != (T,):
        raise DemoFormatError(
            str(npz_path),
            f"inconsistent shapes: T_world_ee {arrays['T_world_ee'].shape}, "
            f"gripper_closed {arrays['gripper_closed'].shape}, expected T = {T}",
        )
    names = tuple(meta["object_names"])
    cats = meta.get("object_categories", {})
    clouds = {n: PointCloud(n, cats.get(n, ""), pts) for n, pts in clouds_raw.items()}
    steps = RecordedSteps(**arrays, object_names=names, clouds=clouds)
    known = {
        "format_version",
        "name",
        "skills",
        "object_names",
        "object_categories",
        "n_steps",
        "control_hz",
        "gripper_force_n",
        "tcp",
        "scene",
    }
    return Demo(
        meta["name"],
        tuple(meta["skills"]),
        dict(meta["scene"]),
        steps,
        float(meta["control_hz"]),
        float(meta["gripper_force_n"]),
        {k: v for k, v in meta.items() if k not in known},
    )


# ----------------------------------------------------------------------------------------------- steps


def demo_to_steps(demo: Demo, use_commanded: bool = False) -> list[Step]:
    """The recorded trajectory as execution steps: runs of TCP set-points (the measured TCP poses, or the
    commanded ones with ``use_commanded``) split at gripper switches into ``GripperCommand``s (which
    return at once: the recorded rows while the fingers moved are set-points too)."""
    Ts = demo.steps.T_world_ee_command if use_commanded else demo.steps.T_world_ee
    closed = demo.steps.gripper_closed
    steps: list[Step] = []
    start = 1
    for i in range(1, len(closed)):
        if closed[i] != closed[i - 1]:
            if i > start:
                steps.append(EESetpoints(Ts[start:i]))
            steps.append(GripperCommand(bool(closed[i]), demo.gripper_force_n, 0.0))
            start = i
    if len(closed) > start:
        steps.append(EESetpoints(Ts[start:]))
    return steps
