"""Scripted demonstrations: record, save, load and replay the tabletop demos.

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
the same controller a planner's plan would. The recording keeps only what a teleoperated robot would
log (see ``domains/tabletop/demos/README.md``). :func:`replay_demo` re-creates the demo's recorded
layout and sends the recorded TCP trajectory and gripper commands open loop.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand, JointPath, Outcome, Step
from nodtamp.errors import DemoFormatError, InvalidInputError, UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix, backed_off, interpolate_poses, invert_pose, lifted, make_pose
from nodtamp.perception import PointCloud
from nodtamp.sim.recorder import DemoRecorder, RecordedSteps
from nodtamp.tasks.scene import Scene

__all__ = [
    "DEMOS",
    "DEMO_FORMAT_VERSION",
    "Demo",
    "DemoSpec",
    "demo_to_steps",
    "load_demo",
    "record_demo",
    "record_demos",
    "replay_demo",
    "save_demo",
]

DEMO_FORMAT_VERSION = 1
GRIPPER_FORCE_N = 40.0
CONTROL_HZ = 20.0


# ----------------------------------------------------------------------------------------------- records


@dataclass(frozen=True, eq=False)
class Demo:
    """One recorded demonstration.

    Fields:
        name: demo name (file stem).
        skills: the demonstrator's skill labels, in order: dicts with ``name``, ``mode``
            (``hand-object`` / ``object-object``), ``objects`` and the control-step range ``[start, end)``.
        scene: the recorded layout (instances and settled initial poses) and the goal.
        steps: per-control-step arrays (see ``RecordedSteps``).
        control_hz: control rate of the rows; gripper_force_n: finger force of the close commands.
        meta: everything else (seed, noise levels, cameras, recording outcome).
    """

    name: str
    skills: tuple[dict[str, Any], ...]
    scene: Scene
    steps: RecordedSteps
    control_hz: float = CONTROL_HZ
    gripper_force_n: float = GRIPPER_FORCE_N
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def clouds(self) -> dict[str, PointCloud]:
        return self.steps.clouds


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


# ----------------------------------------------------------------------------------------------- scripting


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _perturb(T: np.ndarray, rng: np.random.Generator, pos_sigma: float, rot_sigma_rad: float) -> np.ndarray:
    """T with a small random offset in its own frame (position metres, rotation radians, per axis)."""
    if pos_sigma <= 0 and rot_sigma_rad <= 0:
        return T.copy()
    dR = axis_angle_to_matrix(rng.normal(0.0, rot_sigma_rad, 3)) if rot_sigma_rad > 0 else np.eye(3)
    return T @ make_pose(dR, rng.normal(0.0, pos_sigma, 3) if pos_sigma > 0 else np.zeros(3))


class _Script:
    """Builds steps from waypoints: minimum-jerk timing, optional slow wobble on Cartesian moves, and
    joint-space moves (IK at the goal, closest to the current posture) for the large transfers, so the
    arm never has to swap IK branches mid-path."""

    def __init__(self, backend: Any, rng: np.random.Generator, noise: float):
        self.backend, self.rng, self.noise = backend, rng, noise
        self.hz = backend.controller.control_hz
        self.kin = backend.robot.kinematics
        self.q = backend.controller.q_target.copy()
        self.T = self.kin.fk(self.q)
        self.steps: list[Step] = []

    def move(self, T_goal: np.ndarray, duration_s: float, wobble_m: float = 0.001) -> None:
        """Straight line (position) and slerp (rotation) to ``T_goal`` (4, 4)."""
        n = max(2, int(math.ceil(duration_s * self.hz)))
        tau = np.arange(1, n + 1) / n
        poses = interpolate_poses(self.T, T_goal, _min_jerk(tau))
        amp = wobble_m * self.noise
        if amp > 0:
            # A slow human-like wobble that vanishes at both ends, so waypoints stay where they are.
            freq = self.rng.uniform(0.5, 1.5, 3)
            phase = self.rng.uniform(0, 2 * np.pi, 3)
            a = self.rng.normal(0.0, amp, 3)
            wob = np.sin(np.pi * tau)[:, None] * a * np.sin(2 * np.pi * freq * tau[:, None] + phase)
            poses[:, :3, 3] += wob
        for T in poses:  # follow the controller's IK to know the posture at the end
            res = self.kin.ik_local(T, self.q)
            if not res.success:
                res = self.kin.ik(T, self.q, n_random=8, max_joint_jump=0.6)
            if not res.success:
                raise RuntimeError(
                    f"scripted waypoint unreachable along a Cartesian move: {T[:3, 3].round(3)}"
                )
            self.q = res.q
        self.steps.append(EESetpoints(poses))
        self.T = np.array(T_goal, dtype=float)

    def move_joint(self, T_goal: np.ndarray, duration_s: float) -> None:
        """Joint-space minimum-jerk move to the IK solution of ``T_goal`` closest to the current posture,
        with every joint at least 0.15 rad inside its limits (room for the Cartesian moves that follow)."""
        from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER, PandaKinematics

        comfy = PandaKinematics(self.kin.T_world_base, JOINT_LOWER + 0.15, JOINT_UPPER - 0.15)
        res = comfy.ik(T_goal, np.clip(self.q, comfy.lower, comfy.upper), n_random=30, rng=self.rng)
        if not res.success:
            res = self.kin.ik(T_goal, self.q, n_random=30, rng=self.rng)
        if not res.success:
            raise RuntimeError(f"scripted waypoint unreachable: {np.asarray(T_goal)[:3, 3].round(3)}")
        n = max(2, int(math.ceil(duration_s * self.hz)))
        s = _min_jerk(np.arange(1, n + 1) / n)[:, None]
        self.steps.append(JointPath(self.q + (res.q - self.q) * s))
        self.q = res.q
        self.T = self.kin.fk(res.q)

    def grip(self, close: bool, wait_s: float = 0.8) -> None:
        self.steps.append(GripperCommand(close, GRIPPER_FORCE_N, wait_s))

    def run(self, final: bool = False) -> Outcome:
        out = self.backend.execute(self.steps, check_goal=final, settle_s=None if final else 0.0)
        self.steps = []
        if not out.completed:
            raise RuntimeError(f"scripted demo aborted: {out.messages}")
        # Continue from the posture the controller actually ended at.
        self.q = self.backend.controller.q_target.copy()
        self.T = self.kin.fk(self.q)
        return out

    def pick(self, G: np.ndarray, name: str, lift_m: float) -> np.ndarray:
        """Approach grasp pose G from 10 cm back along its axis, close, lift ``lift_m``; returns the
        measured ``T_ee_obj`` of object ``name`` in the hand."""
        self.move_joint(backed_off(G, 0.10), 2.5)
        self.move(G, 1.5, wobble_m=0.0)
        self.grip(True)
        self.move(lifted(G, lift_m), 1.5)
        self.run()
        return self.in_hand(name)

    def in_hand(self, name: str) -> np.ndarray:
        """Measured ``T_ee_obj``: where the object actually sits in the hand (the demonstrator looks)."""
        return invert_pose(self.backend.robot.T_world_ee()) @ self.backend.world.get_pose(name)


def _script_mug_handle_cabinet(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    from nodtamp.tasks.mug_insertion import mug_cabinet_pose, mug_cabinet_preinsert_offset

    mug, cab = scene.object("mug").instance, scene.object("cabinet").instance
    world = backend.world
    s = _Script(backend, rng, noise)
    G = _perturb(
        world.get_pose("mug") @ mug.frame("handle_grasp"), rng, 0.0015 * noise, math.radians(1.0) * noise
    )
    T_ee_mug = s.pick(G, "mug", lift_m=0.12)
    T_cab = world.get_pose("cabinet")
    T_goal = _perturb(mug_cabinet_pose(mug, cab, T_cab), rng, 0.001 * noise, math.radians(0.5) * noise)
    T_goal = lifted(T_goal, 0.004)  # let go just above the floor
    pre = T_goal.copy()
    pre[:3, 3] += T_cab[:3, :3] @ mug_cabinet_preinsert_offset(mug, cab)
    s.move_joint(lifted(pre, 0.08) @ invert_pose(T_ee_mug), 3.0)
    s.move(pre @ invert_pose(T_ee_mug), 1.5)
    s.move(T_goal @ invert_pose(T_ee_mug), 3.0, wobble_m=0.0)
    s.grip(False)
    G_release = T_goal @ invert_pose(T_ee_mug)
    s.move(backed_off(G_release, 0.10), 2.0, wobble_m=0.0)
    s.move(lifted(backed_off(G_release, 0.10), 0.10), 1.5)
    return s.run(final=True)


def _script_mug_rim_bin(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    mug, b = scene.object("mug").instance, scene.object("bin").instance
    world = backend.world
    s = _Script(backend, rng, noise)
    G = _perturb(
        world.get_pose("mug") @ mug.frame("rim_grasp"), rng, 0.0015 * noise, math.radians(1.0) * noise
    )
    T_ee_mug = s.pick(G, "mug", lift_m=0.15)
    T_bin = world.get_pose("bin")
    # Mug upright over the bin's centre, keeping its current yaw relative to the bin; base 1 cm above
    # the floor when let go.
    yaw = math.atan2(world.get_pose("mug")[1, 0], world.get_pose("mug")[0, 0])
    from nodtamp.tasks.task import rot_z

    c = T_bin[:3, 3] + T_bin[:3, :3] @ np.array([0.0, 0.0, b.floor + 0.01])
    T_goal = _perturb(make_pose(rot_z(yaw), c), rng, 0.003 * noise, math.radians(1.0) * noise)
    above = lifted(T_goal, b.size_z + 0.05)
    s.move_joint(above @ invert_pose(T_ee_mug), 3.0)
    s.move(T_goal @ invert_pose(T_ee_mug), 2.0, wobble_m=0.0)
    s.grip(False)
    s.move(lifted(T_goal @ invert_pose(T_ee_mug), 0.15), 2.0, wobble_m=0.0)
    return s.run(final=True)


def _script_frame_stand(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    from nodtamp.tasks.tool_hang import frame_grasp_tcp, frame_stand_pose

    frame, stand = scene.object("frame").instance, scene.object("stand").instance
    world = backend.world
    s = _Script(backend, rng, noise)
    G = _perturb(
        world.get_pose("frame") @ frame_grasp_tcp(frame), rng, 0.0015 * noise, math.radians(1.0) * noise
    )
    G[2, 3] = max(G[2, 3], world.get_pose("frame")[2, 3] + 0.0025)  # never push the fingertips into the table
    T_ee_frame = s.pick(G, "frame", lift_m=0.15)
    T_stand = world.get_pose("stand")
    T_in = _perturb(frame_stand_pose(frame, stand, T_stand), rng, 0.001 * noise, math.radians(0.5) * noise)
    T_above = lifted(T_in, 0.05 + 0.04)  # peg tip 4 cm above the hole's mouth
    s.move_joint(lifted(T_above, 0.05) @ invert_pose(T_ee_frame), 3.5)
    s.move(T_above @ invert_pose(T_ee_frame), 1.5)
    s.move(T_in @ invert_pose(T_ee_frame), 3.0, wobble_m=0.0)
    s.grip(False)
    G_release = T_in @ invert_pose(T_ee_frame)
    s.move(backed_off(G_release, 0.08), 1.5, wobble_m=0.0)
    s.move(lifted(backed_off(G_release, 0.08), 0.08), 1.5)
    return s.run(final=True)


def _script_tool_hang(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    from nodtamp.tasks.tool_hang import hang_waypoints, tool_grasp_tcp, tool_hook_pose

    tool, frame = scene.object("tool").instance, scene.object("frame").instance
    world = backend.world
    s = _Script(backend, rng, noise)
    G = _perturb(
        world.get_pose("tool") @ tool_grasp_tcp(tool), rng, 0.0015 * noise, math.radians(1.0) * noise
    )
    G[2, 3] = max(G[2, 3], 0.0098)
    T_ee_tool = s.pick(G, "tool", lift_m=0.15)
    T_frame = world.get_pose("frame")  # as it settled in the stand
    # Threading the ring over the hook's tip is the careful part: the demonstrator slows down and lines
    # the ring up with the arm (no extra noise), see ``hang_waypoints`` for the clearances.
    ring = {
        label: tool_hook_pose(tool, frame, T_frame, al, rz, tl) @ invert_pose(T_ee_tool)
        for label, al, rz, tl in hang_waypoints(tool, frame)
    }
    s.move_joint(lifted(ring["approach"], 0.06), 3.5)
    s.move(ring["approach"], 1.5)
    s.move(ring["over"], 1.5, wobble_m=0.0)
    s.move(ring["lowered"], 1.0, wobble_m=0.0)
    s.move(ring["at_hook"], 2.0, wobble_m=0.0)
    s.move(ring["square"], 1.5, wobble_m=0.0)
    s.move(ring["resting"], 1.0, wobble_m=0.0)
    s.grip(False)
    s.move(backed_off(ring["resting"], 0.08), 1.5, wobble_m=0.0)
    s.move(lifted(backed_off(ring["resting"], 0.08), 0.06), 1.0)
    return s.run(final=True)


# ----------------------------------------------------------------------------------------------- scenes


def _mug_insertion_scene(seed: int) -> Scene:
    from nodtamp.tasks import MugInsertion

    return MugInsertion().make_scene(seed, split="demo")


def _mug_bin_scene(seed: int) -> Scene:
    """One mug and one bin: the TableClear demo layout without the second pair."""
    from nodtamp.tasks import TableClear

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
    from nodtamp.tasks import ToolHang

    sc = ToolHang().make_scene(seed, split="demo")
    return dataclasses.replace(sc, goal=(("in", "frame", "stand"),), meta={**sc.meta, "stage": "frame"})


def _tool_scene(seed: int) -> Scene:
    from nodtamp.tasks import ToolHang

    task = ToolHang()
    return task.assembled_scene(task.make_scene(seed, split="demo"))


DEMOS: dict[str, DemoSpec] = {
    "mug_handle_cabinet": DemoSpec(
        "mug_handle_cabinet",
        _mug_insertion_scene,
        _script_mug_handle_cabinet,
        (
            ("mug_handle_pick", "hand-object", ("mug",)),
            ("mug_cabinet_insert", "object-object", ("mug", "cabinet")),
        ),
    ),
    "mug_rim_bin": DemoSpec(
        "mug_rim_bin",
        _mug_bin_scene,
        _script_mug_rim_bin,
        (("mug_rim_pick", "hand-object", ("mug",)), ("mug_bin_place", "object-object", ("mug", "bin"))),
    ),
    "frame_stand": DemoSpec(
        "frame_stand",
        _frame_scene,
        _script_frame_stand,
        (
            ("frame_pick", "hand-object", ("frame",)),
            ("frame_stand_insert", "object-object", ("frame", "stand")),
        ),
    ),
    "tool_hang": DemoSpec(
        "tool_hang",
        _tool_scene,
        _script_tool_hang,
        (("tool_pick", "hand-object", ("tool",)), ("tool_hang", "object-object", ("tool", "frame"))),
        # The ring is threaded over the hook's tip from about 140 rows (7 s) before its release. The default
        # 20 rows keep only its last drop onto the arm and leave the threading to the motion planner, whose
        # conservative collision models cannot pass the 3-6 mm the ring has around the tip (measured on
        # ToolHang seeds 7 and 9: the ring stuck on the tip, 30 mm short of the hook point).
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
    from nodtamp.tasks.task import make_scene_backend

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
    cams = [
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
    meta = {
        "seed": seed,
        "noise_scale": noise,
        "cameras": cams,
        "recording_goal": outcome.info.get("goal"),
        "physics_time_step_s": backend.world.time_step,
    }
    return Demo(
        name, _skill_labels(spec, steps), settled, steps, backend.controller.control_hz, GRIPPER_FORCE_N, meta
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
        "object_categories": {o.name: o.category for o in demo.scene.objects},
        "n_steps": len(demo.steps),
        "control_hz": demo.control_hz,
        "gripper_force_n": demo.gripper_force_n,
        "tcp": "Panda TCP: 0.1034 m along panda_hand z (between the fingertip pads); z approach, y closing",
        "scene": demo.scene.to_dict(),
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
        Scene.from_dict(meta["scene"]),
        steps,
        float(meta["control_hz"]),
        float(meta["gripper_force_n"]),
        {k: v for k, v in meta.items() if k not in known},
    )


# ----------------------------------------------------------------------------------------------- replay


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
    from nodtamp.sim.world import FIXED_CATEGORIES
    from nodtamp.tasks.task import make_scene_backend, rot_z

    scene = demo.scene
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
