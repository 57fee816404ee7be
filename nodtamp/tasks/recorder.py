"""Demonstration recording in PyBullet: the TCP trajectory, gripper commands and contacts at control rate.

A :class:`DemoRecorder` hooks into a ``PyBulletBackend``'s controller. :meth:`DemoRecorder.start` takes
one observation and stores the initial segmented point cloud of every object (what the robot perceives),
then every control step appends the measured and commanded TCP pose, joints, gripper command and width,
finger-object contacts, object-object and object-table contacts, the simulator's held object and the
ground-truth object poses (which is why recording belongs to the tasks layer). :meth:`DemoRecorder.stop`
returns the arrays as a ``nodtamp.skills.demo.RecordedSteps``; ``nodtamp.skills.demo.save_demo`` writes
them in the format documented in ``domains/tabletop/demos/README.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pybullet as p

from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.sim.backend import PyBulletBackend
from nodtamp.sim.controller import ControlStepInfo
from nodtamp.sim.robot import CONTACT_DISTANCE_M
from nodtamp.skills.demo import RecordedSteps

__all__ = ["DemoRecorder"]


class DemoRecorder:
    """Records a ``PyBulletBackend`` at control rate while steps are executed.

    Args:
        backend: the simulation to record.
        n_points: points per object cloud; noise_sigma_m: depth noise of the initial clouds.
    """

    def __init__(
        self,
        backend: PyBulletBackend,
        n_points: int = 2000,
        noise_sigma_m: float = 0.0,
        rng: np.random.Generator | int | None = 0,
    ):
        self.backend = backend
        self.n_points, self.noise_sigma_m, self.rng = n_points, noise_sigma_m, rng
        self.names: tuple[str, ...] = ()
        self._rows: list[dict[str, Any]] = []
        self.clouds: dict[str, PointCloud] = {}
        self._active = False

    def start(self) -> None:
        """Observe the initial scene (clouds) and record row 0; then record every control step."""
        b = self.backend
        self.names = tuple(b.world.objects)
        self.clouds = segment_point_clouds(
            b.observe(), self.n_points, noise_sigma_m=self.noise_sigma_m, rng=self.rng
        )
        c = b.controller
        self._rows = [
            self._row(
                ControlStepInfo(
                    c.step_index,
                    b.world.time_s,
                    c.q_target.copy(),
                    b.robot.T_world_ee(c.q_target),
                    b.robot.gripper_closed,
                )
            )
        ]
        c.callbacks.append(self._on_step)
        self._active = True

    def _on_step(self, info: ControlStepInfo) -> None:
        if self._active:
            self._rows.append(self._row(info))

    def _row(self, info: ControlStepInfo) -> dict[str, Any]:
        b = self.backend
        world, robot, client = b.world, b.robot, b.world.client
        bodies = [world.object(n).body_id for n in self.names]
        K = len(bodies)
        fingers = np.array([robot.finger_contacts(bid) for bid in bodies], dtype=bool).reshape(K, 2)
        objc = np.zeros((K, K), dtype=bool)
        index = {bid: i for i, bid in enumerate(bodies)}
        table = np.zeros(K, dtype=bool)
        for i, bid in enumerate(bodies):
            for cp in p.getContactPoints(bodyA=bid, physicsClientId=client):
                if cp[8] > CONTACT_DISTANCE_M:
                    continue
                other = cp[2]
                if other in index:
                    objc[i, index[other]] = objc[index[other], i] = True
                elif other == world.table_id:
                    table[i] = True
        held = b.grasp.held_name
        return {
            "time_s": info.time_s,
            "T_world_ee": robot.T_world_ee(),
            "T_world_ee_command": info.T_target,
            "joint_positions": robot.joint_positions(),
            "joint_targets": info.q_target,
            "gripper_closed": info.gripper_closed,
            "gripper_width": robot.gripper_width(),
            "finger_contacts": fingers,
            "object_contacts": objc,
            "table_contacts": table,
            "held_object": self.names.index(held) if held in self.names else -1,
            "T_world_obj": np.stack([world.get_pose(n) for n in self.names]) if K else np.zeros((0, 4, 4)),
        }

    def stop(self) -> RecordedSteps:
        """Stop recording and return the arrays."""
        self._active = False
        if self._on_step in self.backend.controller.callbacks:
            self.backend.controller.callbacks.remove(self._on_step)
        rows = self._rows
        stack = {k: np.stack([np.asarray(r[k]) for r in rows]) for k in rows[0]}
        return RecordedSteps(
            time_s=stack["time_s"].astype(float),
            T_world_ee=stack["T_world_ee"].astype(float),
            T_world_ee_command=stack["T_world_ee_command"].astype(float),
            joint_positions=stack["joint_positions"].astype(float),
            joint_targets=stack["joint_targets"].astype(float),
            gripper_closed=stack["gripper_closed"].astype(bool),
            gripper_width=stack["gripper_width"].astype(float),
            finger_contacts=stack["finger_contacts"].astype(bool),
            object_contacts=stack["object_contacts"].astype(bool),
            table_contacts=stack["table_contacts"].astype(bool),
            held_object=stack["held_object"].astype(np.int64),
            T_world_obj=stack["T_world_obj"].astype(float),
            object_names=self.names,
            clouds=dict(self.clouds),
        )
