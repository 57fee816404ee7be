"""Recording a demonstration from user code: a scene you describe, the moves you script or stream.

The user plays the teleoperator. A :class:`DemoSession` loads a scene (a ``Scene``, or a scene spec file
as in ``problems/``), lets the objects settle, takes the initial point clouds and then records every
control step of what you send it:

* :class:`MoveTo`: the TCP to a world pose ``T_world_ee`` (4, 4), minimum-jerk over ``duration_s``, in a
  straight line or (``joint_space=True``) by a joint move to the IK solution nearest the current posture
  (for large transfers);
* :class:`MoveBy`: a teleoperation delta, the TCP translated by ``dxyz_m`` (world axes, metres) and
  rotated by ``drot_rad`` (axis-angle in world axes, about the TCP) -- a keyboard or space-mouse stream
  is an iterator of these;
* :class:`Grip`: close or open the gripper and wait ``wait_s``.

``session.view`` is what a human demonstrator sees (ground truth: object poses, their shapes' semantic
frames, what sits in the hand), so a script can aim at the objects. :meth:`DemoSession.finish` checks the
demo's goal in the simulator, labels its skills (one per gripper switch) and returns a
``nodtamp.skills.demo.Demo`` in the format of ``domains/tabletop/demos/README.md``; ``save_demo`` writes
it, ``nodtamp add-demo`` adds it to a domain. A worked example is in that README.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from nodtamp.errors import InvalidInputError, NodTampError, UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix, invert_pose
from nodtamp.skills.demo import GRIPPER_FORCE_N, Demo
from nodtamp.skills.segmentation import segment_demo
from nodtamp.tasks.demo_scripts import WaypointScript
from nodtamp.tasks.demonstrator import camera_meta
from nodtamp.tasks.recorder import DemoRecorder
from nodtamp.tasks.scene import GoalAtom, Scene
from nodtamp.tasks.task import check_scene_goal, make_scene_backend

__all__ = ["Command", "DemoSession", "Grip", "MoveBy", "MoveTo", "SceneView", "record_demo_script"]


@dataclass(frozen=True)
class MoveTo:
    """Move the TCP to ``T_world_ee`` (4, 4) in ``duration_s`` seconds (minimum jerk); straight in
    Cartesian space, or by a joint-space move when ``joint_space``."""

    T_world_ee: np.ndarray
    duration_s: float = 2.0
    joint_space: bool = False


@dataclass(frozen=True)
class MoveBy:
    """Teleoperation delta: translate the TCP by ``dxyz_m`` (3,) and rotate it by ``drot_rad`` (3,)
    (axis-angle, world axes, about the TCP) in ``duration_s`` seconds."""

    dxyz_m: Sequence[float] = (0.0, 0.0, 0.0)
    drot_rad: Sequence[float] = (0.0, 0.0, 0.0)
    duration_s: float = 0.5


@dataclass(frozen=True)
class Grip:
    """Close (``close=True``) or open the gripper, then wait ``wait_s`` seconds."""

    close: bool
    wait_s: float = 0.8


Command = MoveTo | MoveBy | Grip


class SceneView:
    """What the demonstrator sees (ground truth, for scripting the demo only; the planner never gets it)."""

    def __init__(self, backend: Any, scene: Scene):
        self._backend, self._scene = backend, scene

    @property
    def names(self) -> list[str]:
        return self._scene.names

    def T_world_obj(self, name: str) -> np.ndarray:
        """The object's current pose (4, 4)."""
        return self._backend.world.get_pose(self._scene.object(name).name)

    def instance(self, name: str) -> Any:
        """The object's shape (``nodtamp.shapes`` instance: its parameters and ``frames()``)."""
        return self._scene.object(name).instance

    def frame(self, name: str, frame_name: str) -> np.ndarray:
        """A semantic frame of the object in the world, ``T_world_frame`` (4, 4), e.g. ``rim_grasp``."""
        return self.T_world_obj(name) @ self.instance(name).frame(frame_name)

    def T_world_ee(self) -> np.ndarray:
        """The measured TCP pose (4, 4)."""
        return self._backend.robot.T_world_ee()

    def T_ee_obj(self, name: str) -> np.ndarray:
        """Where the object sits relative to the TCP (4, 4): after a grasp, its pose in the hand."""
        return invert_pose(self.T_world_ee()) @ self.T_world_obj(name)


def _check_pose(what: str, T: Any) -> np.ndarray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InvalidInputError(what, f"array of shape {T.shape}", "a finite (4, 4) pose T_world_ee")
    return T


class DemoSession:
    """One demonstration being recorded in ``scene`` (see the module docstring).

    Args:
        scene: the layout (objects and initial poses); its ``goal`` is checked by :meth:`finish` unless
            ``finish(goal=...)`` gives one.
        seed: seeds the initial clouds' sampling; n_points: points per object cloud; gui: show PyBullet.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        seed: int = 0,
        n_points: int = 2000,
        gui: bool = False,
        mesh_cache_dir: str | os.PathLike[str] | None = None,
    ):
        self.scene, self.seed = scene, int(seed)
        self.backend = make_scene_backend(scene, gui=gui, mesh_cache_dir=mesh_cache_dir)
        try:
            self.settled = scene.with_poses(self.backend.world.object_poses())
            self.view = SceneView(self.backend, self.settled)
            self.recorder = DemoRecorder(self.backend, n_points=n_points, rng=self.seed)
            self.recorder.start()
            self._script = WaypointScript(self.backend, np.random.default_rng(self.seed), noise=0.0)
        except Exception:
            self.backend.close()
            raise
        self.commands = 0
        self._done = False

    @classmethod
    def from_spec(cls, path: str | os.PathLike[str], seed: int = 0, **kwargs: Any) -> DemoSession:
        """A session on a seeded layout of the scene spec file at ``path`` (the ``problems/*.scene.json``
        format; no PDDL problem is needed, since the demo may use a relation the domain does not know yet)."""
        from nodtamp.tasks.spec import scene_from_spec_file

        return cls(scene_from_spec_file(path, seed), seed=seed, **kwargs)

    # ------------------------------------------------------------------------------------------ commands

    def run(self, commands: Iterable[Command] | Command) -> None:
        """Execute commands in order, each as soon as it arrives (a generator may look at ``view`` between
        them). An unreachable pose or an unknown command is an ``InvalidInputError`` naming it."""
        if isinstance(commands, (MoveTo, MoveBy, Grip)):
            commands = [commands]
        for cmd in commands:
            self._execute(cmd)

    def _execute(self, cmd: Any) -> None:
        if self._done:
            raise InvalidInputError("command", type(cmd).__name__, "commands before finish()")
        i, s = self.commands, self._script
        what = f"command {i} ({type(cmd).__name__})"
        try:
            if isinstance(cmd, MoveTo):
                T = _check_pose(f"{what} T_world_ee", cmd.T_world_ee)
                if cmd.joint_space:
                    s.move_joint(T, float(cmd.duration_s))
                else:
                    s.move(T, float(cmd.duration_s), wobble_m=0.0)
            elif isinstance(cmd, MoveBy):
                d, r = np.asarray(cmd.dxyz_m, dtype=float), np.asarray(cmd.drot_rad, dtype=float)
                if d.shape != (3,) or r.shape != (3,) or not np.all(np.isfinite(np.r_[d, r])):
                    raise InvalidInputError(f"{what} dxyz_m / drot_rad", (d.shape, r.shape), "two finite 3-vectors")
                T = s.T.copy()
                T[:3, :3] = axis_angle_to_matrix(r) @ T[:3, :3]
                T[:3, 3] += d
                s.move(T, max(float(cmd.duration_s), 1.0 / s.hz), wobble_m=0.0)
            elif isinstance(cmd, Grip):
                s.grip(bool(cmd.close), float(cmd.wait_s))
            else:
                raise InvalidInputError(f"command {i}", type(cmd).__name__, "MoveTo, MoveBy or Grip")
            s.run()
        except RuntimeError as e:  # the scripted primitives' unreachable pose or aborted execution
            s.steps = []
            raise InvalidInputError(what, str(e), "a TCP pose the Panda can reach from its current posture") from e
        self.commands += 1

    # ------------------------------------------------------------------------------------------ the demo

    def finish(
        self,
        name: str,
        skills: Sequence[str | Mapping[str, Any]],
        *,
        goal: Sequence[GoalAtom] | None = None,
        settle_s: float = 1.0,
    ) -> Demo:
        """Stop recording, check the goal and return the demo named ``name``.

        ``skills`` labels the segments in order, one per gripper switch (a close is a hand-object skill,
        an open an object-object one): names such as ``"bowl_rim_pick"``, or dicts ``{"name": ...,
        "type": "stack", "horizon": 60}`` (``type``: the skill type, default the name's last word;
        ``horizon``: control rows the skill keeps before its switch). ``goal``: atoms such as
        ``("stacked", "bowl_top", "bowl_base")`` judged by the simulator's predicates (default: the
        scene's goal), after a hold of ``settle_s`` seconds and then once every loose object is at rest (at
        most the backend's ``settle_max_s``). Raises ``NodTampError`` when the goal is not reached or the
        labels do not fit.
        """
        if self._done:
            raise InvalidInputError("finish", "called twice", "one finish() per session")
        self._done = True
        # Judged at rest, as a trial is: a stacked bowl may still rock a little after the hold.
        self.backend.settle(settle_s, until_rest=True)
        steps = self.recorder.stop()
        atoms = tuple(tuple(a) for a in (goal if goal is not None else self.scene.goal))
        for atom in atoms:
            for obj in atom[1:]:
                if obj not in self.scene.names:
                    raise UnknownNameError(f"object in goal atom {atom}", obj, self.scene.names)
        judged = Scene(self.scene.task, self.scene.seed, self.settled.objects, atoms, self.scene.settle_s)
        ok, details = check_scene_goal(self.backend.world, self.backend.robot, judged)
        if atoms and not ok:
            raise NodTampError(f"demo {name!r} did not reach its goal {list(atoms)}: {details}")
        labels = _labels(name, steps.gripper_closed, skills)
        meta = {
            "seed": self.seed,
            "noise_scale": 0.0,
            "cameras": camera_meta(self.backend),
            "recording_goal": details,
            "physics_time_step_s": self.backend.world.time_step,
            "recorded_by": "nodtamp.tasks.demo_session",
        }
        scene = Scene(self.scene.task, self.scene.seed, self.settled.objects, atoms, self.scene.settle_s,
                      dict(self.scene.meta))
        demo = Demo(name, labels, scene.to_dict(), steps, self.backend.controller.control_hz, GRIPPER_FORCE_N, meta)
        segments = segment_demo(demo)  # the demo must segment the way it was labelled
        labels = tuple({**lab, "objects": list(seg.objects)} for lab, seg in zip(labels, segments, strict=True))
        return Demo(name, labels, demo.scene, steps, demo.control_hz, demo.gripper_force_n, meta)

    def close(self) -> None:
        self.backend.close()

    def __enter__(self) -> DemoSession:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _labels(
    name: str, closed: np.ndarray, skills: Sequence[str | Mapping[str, Any]]
) -> tuple[dict[str, Any], ...]:
    """One label per gripper switch: ``{"name", "mode", "start", "end"}`` plus the user's extra keys."""
    closed = np.asarray(closed, dtype=bool)
    switches = [int(r) for r in np.flatnonzero(closed[1:] != closed[:-1]) + 1]
    if closed[0]:  # an open with nothing picked yet is not a skill (segmentation skips it)
        switches = switches[1:]
    if isinstance(skills, (str, Mapping)) or len(skills) != len(switches):
        raise InvalidInputError(
            f"skills of demo {name!r}", skills if isinstance(skills, (str, Mapping)) else list(skills),
            f"{len(switches)} labels, one per gripper switch (close = pick, open = place/insert/...)",
        )
    out, start = [], 0
    for k, (row, label) in enumerate(zip(switches, skills, strict=True)):
        d = {"name": label} if isinstance(label, str) else dict(label)
        if not isinstance(d.get("name"), str) or not d["name"]:
            raise InvalidInputError(f"skills[{k}] of demo {name!r}", label, 'a name or {"name": ..., ...}')
        d.update(mode="hand-object" if closed[row] else "object-object", start=start, end=row)
        out.append(d)
        start = row
    return tuple(out)


def record_demo_script(
    scene: Scene,
    script: Iterable[Command] | Callable[[SceneView], Iterable[Command]],
    name: str,
    skills: Sequence[str | Mapping[str, Any]],
    *,
    goal: Sequence[GoalAtom] | None = None,
    seed: int = 0,
    **kwargs: Any,
) -> Demo:
    """Record one demo in ``scene``: ``script`` is a sequence of commands or a function of the
    :class:`SceneView` returning (or yielding) them; see :meth:`DemoSession.finish` for the rest."""
    with DemoSession(scene, seed=seed, **kwargs) as session:
        session.run(script(session.view) if callable(script) else script)
        return session.finish(name, skills, goal=goal)
