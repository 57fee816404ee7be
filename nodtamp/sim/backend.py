"""``PyBulletBackend``: the ``nodtamp.backend.Backend`` protocol over a PyBullet world with a Panda."""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nodtamp.backend import Observation, Outcome, Step, StepReport
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import pos_quat_xyzw_from_pose
from nodtamp.perception import CameraSpec
from nodtamp.sim.controller import Controller
from nodtamp.sim.grasp import GraspManager, GraspMode
from nodtamp.sim.render import render_pybullet
from nodtamp.sim.robot import PandaRobot
from nodtamp.sim.video import GifRecorder
from nodtamp.sim.world import World

# Before the goal is judged: every loose object below these speeds (m/s, rad/s), checked this often (s).
REST_LIN_TOL, REST_ANG_TOL, REST_CHECK_S = 0.01, 0.1, 0.05

__all__ = ["GoalReport", "PyBulletBackend", "tabletop_cameras"]


@dataclass(frozen=True)
class GoalReport:
    """A goal check: ``success`` and ground-truth ``details`` (for reporting)."""

    success: bool
    details: Mapping[str, Any] = field(default_factory=dict)
    message: str = ""


GoalFn = Callable[["PyBulletBackend"], GoalReport]


def tabletop_cameras(
    target: Sequence[float] = (0.52, 0.0, 0.06),
    distance: float = 1.0,
    width: int = 320,
    height: int = 240,
    fov_y_deg: float = 50.0,
) -> tuple[CameraSpec, ...]:
    """Four cameras looking at ``target`` from ``distance`` metres: ``front`` (beyond the table, facing
    the robot), ``left`` and ``right`` (40 deg elevation) and ``back`` (over the robot, 65 deg).
    Azimuths are measured about +z from the world +x axis; together they see the table region
    x in [0.25, 0.8], y in [-0.4, 0.4] m."""
    t = np.asarray(target, dtype=float)
    cams = []
    for name, az_deg, el_deg in (
        ("front", 0.0, 40.0),
        ("left", 100.0, 40.0),
        ("right", -100.0, 40.0),
        ("back", 180.0, 65.0),
    ):
        az, el = np.radians(az_deg), np.radians(el_deg)
        eye = t + distance * np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
        cams.append(CameraSpec.looking_at(name, eye, t, width, height, fov_y_deg))
    return tuple(cams)


class PyBulletBackend:
    """Observe / execute in PyBullet.

    Args:
        world: the world (default: a new ``World(gui=gui, mesh_cache_dir=...)`` with an empty table).
        robot: the Panda (default: a new one at the origin in ``world``).
        cameras: cameras rendered by :meth:`observe` (default :func:`tabletop_cameras`).
        goal: ground-truth goal check run by :meth:`execute` after the steps and settling (a task's
            success predicate); without one, success means every step completed.
        control_hz: controller rate (physics runs at the world's time step).
        settle_s: seconds simulated after the steps (arm holding still) before the goal is judged.
        settle_max_s: before judging the goal, the arm keeps holding still until every loose object is at
            rest (:data:`REST_LIN_TOL` / :data:`REST_ANG_TOL`) or this many seconds passed in all: a tool
            hung on a hook swings like a lightly damped pendulum for a few seconds (measured: 5 cm/s one
            second after the release, still at 4.5 s), and a fixed second judged it mid-swing.
        grasp_mode: ``constraint`` (finger friction plus a bounded fixed-constraint aid once both fingers
            touch) or ``friction`` (finger friction alone), see :mod:`nodtamp.sim.grasp`.
    """

    def __init__(
        self,
        world: World | None = None,
        robot: PandaRobot | None = None,
        cameras: Sequence[CameraSpec] | None = None,
        goal: GoalFn | None = None,
        *,
        control_hz: float = 20.0,
        settle_s: float = 1.0,
        settle_max_s: float = 6.0,
        gui: bool = False,
        mesh_cache_dir: str | os.PathLike[str] | None = None,
        grasp_mode: GraspMode | str = GraspMode.CONSTRAINT,
    ):
        self.world = world if world is not None else World(gui=gui, mesh_cache_dir=mesh_cache_dir)
        self.robot = robot if robot is not None else PandaRobot(self.world)
        if self.robot.world is not self.world:
            raise InvalidInputError("robot", "a robot of another world", "a PandaRobot created in `world`")
        self.cameras = tuple(cameras) if cameras is not None else tabletop_cameras()
        self.goal = goal
        self.settle_s = settle_s
        self.settle_max_s = settle_max_s
        self.grasp = GraspManager(self.world, self.robot, mode=grasp_mode)
        self.controller = Controller(self.world, self.robot, self.grasp, control_hz=control_hz)
        self.timings: dict[str, list[float]] = {"render_s": [], "control_step_s": []}

    @property
    def client(self) -> int:
        return self.world.client

    def close(self) -> None:
        self.world.close()

    def __enter__(self) -> PyBulletBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------- observe

    def observe(self) -> Observation:
        """Render every camera; masks map each object name to its body id (the segmentation id)."""
        t0 = time.perf_counter()
        frames = tuple(render_pybullet(self.client, cam) for cam in self.cameras)
        self.timings["render_s"].append(time.perf_counter() - t0)
        masks = {name: (obj.body_id,) for name, obj in self.world.objects.items()}
        categories = {name: obj.category for name, obj in self.world.objects.items()}
        return Observation(
            frames=frames,
            masks=masks,
            joint_positions=self.robot.joint_positions(),
            gripper_width=self.robot.gripper_width(),
            T_world_ee=self.robot.T_world_ee(),
            categories=categories,
        )

    # ----------------------------------------------------------------------------------------- execute

    def settle(self, settle_s: float, *, until_rest: bool = True) -> float:
        """Hold still ``settle_s`` seconds, then (``until_rest``) on until every loose object is at rest, at
        most ``settle_max_s`` seconds in all; returns the seconds held."""
        if settle_s > 0:
            self.controller.hold(settle_s)
        waited = max(settle_s, 0.0)
        while until_rest and waited < self.settle_max_s and not self._scene_at_rest():
            self.controller.hold(REST_CHECK_S)
            waited += REST_CHECK_S
        return waited

    def execute(
        self, steps: Sequence[Step], *, check_goal: bool = True, settle_s: float | None = None
    ) -> Outcome:
        """Run ``steps`` in order (stopping at the first aborted one), hold still ``settle_s`` seconds
        (default: the backend's), then judge the goal (if any and ``check_goal``) once the scene is at rest
        (at most ``settle_max_s`` seconds after the steps)."""
        settle_s = self.settle_s if settle_s is None else settle_s
        reports: list[StepReport] = []
        messages: list[str] = []
        t0 = time.perf_counter()
        n0 = self.controller.step_index
        states = [self._state()]
        for i, step in enumerate(steps):
            rep = self.controller.execute(step)
            reports.append(rep)
            states.append(self._state())
            if not rep.completed:
                messages.append(f"step {i} ({rep.kind}) aborted: {rep.message}")
                break
        self.settle(settle_s, until_rest=self.goal is not None and check_goal)
        n_ctrl = max(1, self.controller.step_index - n0)
        self.timings["control_step_s"].append((time.perf_counter() - t0) / n_ctrl)
        completed = all(r.completed for r in reports)
        info: dict[str, Any] = {
            "object_poses": {n: _pose_record(T) for n, T in self.world.object_poses().items()},
            "held_object": self.grasp.held_name,
            "grasp_events": list(self.grasp.events),
            "step_states": states,
        }
        success = completed
        if self.goal is not None and check_goal:
            report = self.goal(self)
            info["goal"] = dict(report.details)
            if report.message:
                messages.append(report.message)
            success = completed and report.success
        return Outcome(success, tuple(messages), tuple(reports), info)

    @contextlib.contextmanager
    def recording(self, path: str | os.PathLike[str], fps: float = 10.0) -> Iterator[GifRecorder]:
        """A context manager that records everything executed inside it as a GIF at ``path``: a
        :class:`nodtamp.sim.video.GifRecorder` (``fps`` frames per simulated second) renders a viewing
        camera from entry on and writes the file on exit, also when the block raises.

        ``with backend.recording("out.gif"): backend.execute(steps)``
        """
        rec = GifRecorder(self, fps=fps)
        try:
            yield rec
        finally:
            rec.save(path)

    def _state(self) -> dict[str, Any]:
        """Ground truth between steps, for reporting: the held object, every object's position (m) and how
        far its z axis is tilted from the vertical (deg)."""
        poses = self.world.object_poses()
        return {"held": self.grasp.held_name,
                "positions": {n: T[:3, 3].round(4).tolist() for n, T in poses.items()},
                "tilt_deg": {n: round(math.degrees(math.acos(max(-1.0, min(1.0, float(T[2, 2]))))), 1)
                             for n, T in poses.items()}}

    def _scene_at_rest(self) -> bool:
        return all(self.world.at_rest(n, REST_LIN_TOL, REST_ANG_TOL) for n in self.world.objects)


def _pose_record(T: np.ndarray) -> dict[str, list[float]]:
    pos, quat = pos_quat_xyzw_from_pose(T)
    return {"position": pos.round(5).tolist(), "quat_xyzw": quat.round(5).tolist()}
