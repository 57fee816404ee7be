"""The controller: tracks joint paths and TCP set-points at a control rate on top of the physics rate.

Each control step (default 20 Hz) sets new arm joint targets, interpolated linearly over the physics
sub-steps (default 12 x 1/240 s) with a velocity feed-forward, so the arm moves smoothly instead of
jumping to every target; then the grasp manager checks finger contacts and step callbacks (e.g. the
demo recorder) run. TCP set-points are turned into joint targets by IK seeded with the previous
target (continuity), falling back to multi-start IK near it; consecutive set-points or waypoints
further apart than the per-step limits are subdivided.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand, JointPath, Step, StepReport
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import interpolate_poses, pose_distance
from nodtamp.sim.grasp import GraspManager
from nodtamp.sim.robot import PandaRobot
from nodtamp.sim.world import World

__all__ = ["Controller", "ControlStepInfo"]


@dataclass(frozen=True, eq=False)
class ControlStepInfo:
    """What happened in one control step (passed to step callbacks).

    Fields:
        index: control step counter of the controller.
        time_s: simulated time at the end of the step.
        q_target: (7,) commanded joints; T_target: (4, 4) commanded TCP pose (FK of q_target or the
            set-point); gripper_closed: the gripper command in force.
    """

    index: int
    time_s: float
    q_target: np.ndarray
    T_target: np.ndarray
    gripper_closed: bool


class Controller:
    """Joint-position controller of a ``PandaRobot`` with grasp handling.

    Args:
        control_hz: control rate (the physics time step must divide its period).
        max_step_m, max_step_rad: largest TCP translation / rotation per control step (0.3 m/s and
            1.6 rad/s at 20 Hz); larger set-point jumps are subdivided.
        max_joint_step_rad: largest joint change per control step for joint paths (1.2 rad/s at 20 Hz).
    """

    def __init__(
        self,
        world: World,
        robot: PandaRobot,
        grasp: GraspManager | None = None,
        control_hz: float = 20.0,
        max_step_m: float = 0.015,
        max_step_rad: float = 0.08,
        max_joint_step_rad: float = 0.06,
    ):
        self.world, self.robot = world, robot
        self.grasp = grasp or GraspManager(world, robot)
        substeps = 1.0 / (control_hz * world.time_step)
        if control_hz <= 0 or abs(substeps - round(substeps)) > 1e-6 or round(substeps) < 1:
            raise InvalidInputError(
                "control_hz",
                control_hz,
                f"a rate whose period is a multiple of the physics step {world.time_step} s",
            )
        self.control_hz = float(control_hz)
        self.substeps = int(round(substeps))
        self.max_step_m, self.max_step_rad, self.max_joint_step_rad = (
            max_step_m,
            max_step_rad,
            max_joint_step_rad,
        )
        self.q_target = robot.joint_positions()
        self.step_index = 0
        self.callbacks: list[Callable[[ControlStepInfo], None]] = []

    def sync(self) -> None:
        """Take the measured joints as the current target (after teleporting the robot)."""
        self.q_target = self.robot.joint_positions()

    # ----------------------------------------------------------------------------------------- one step

    def control_step(self, q_target: np.ndarray, T_target: np.ndarray | None = None) -> tuple[float, float]:
        """Move to joint targets ``q_target`` (7,) over one control period; return the TCP (position m,
        rotation rad) error of the measured pose against ``T_target`` (default FK of ``q_target``)."""
        q_prev, q_new = self.q_target, np.asarray(q_target, dtype=float)
        qd = (q_new - q_prev) * self.control_hz
        for k in range(self.substeps):
            s = (k + 1) / self.substeps
            self.robot.command_arm(q_prev + s * (q_new - q_prev), qd)
            self.world.step()
        self.q_target = q_new
        self.step_index += 1
        self.grasp.update()
        T_goal = self.robot.T_world_ee(q_new) if T_target is None else T_target
        dp, dr = pose_distance(self.robot.T_world_ee(), T_goal)
        info = ControlStepInfo(
            self.step_index, self.world.time_s, q_new.copy(), np.array(T_goal), self.robot.gripper_closed
        )
        for cb in self.callbacks:
            cb(info)
        return float(dp), float(dr)

    def hold(self, seconds: float) -> StepReport:
        """Keep the current targets for ``seconds`` (rounded up to control steps)."""
        n = int(math.ceil(seconds * self.control_hz - 1e-9))
        errs = [self.control_step(self.q_target) for _ in range(n)]
        return _report("hold", True, errs)

    # ----------------------------------------------------------------------------------------- steps

    def execute(self, step: Step) -> StepReport:
        """Run one step; never raises for unreachable set-points (the report says so)."""
        if isinstance(step, JointPath):
            return self.track_joint_path(step.positions)
        if isinstance(step, EESetpoints):
            return self.track_setpoints(step.T_world_ee)
        if isinstance(step, GripperCommand):
            self.robot.command_gripper(step.close, step.force_n)
            if step.close is False:
                self.grasp.update()  # release at once: the object no longer follows the hand
            rep = self.hold(step.wait_s)
            return _report("gripper", True, [], rep)
        raise InvalidInputError("step", type(step).__name__, "a JointPath, EESetpoints or GripperCommand")

    def track_joint_path(self, positions: np.ndarray) -> StepReport:
        errs: list[tuple[float, float]] = []
        lo, hi = self.robot.kinematics.lower, self.robot.kinematics.upper
        for i, q in enumerate(np.asarray(positions, dtype=float)):
            if np.any(q < lo - 1e-6) or np.any(q > hi + 1e-6):
                return _report("joint_path", False, errs, message=f"waypoint {i} violates the joint limits")
            n = max(1, int(math.ceil(np.abs(q - self.q_target).max() / self.max_joint_step_rad)))
            q0 = self.q_target
            for k in range(1, n + 1):
                errs.append(self.control_step(q0 + (q - q0) * k / n))
        return _report("joint_path", True, errs)

    def track_setpoints(self, T_world_ee: np.ndarray) -> StepReport:
        kin = self.robot.kinematics
        errs: list[tuple[float, float]] = []
        T_prev = kin.fk(self.q_target)
        for i, T in enumerate(np.asarray(T_world_ee, dtype=float)):
            dp, dr = pose_distance(T_prev, T)
            n = max(1, int(math.ceil(max(dp / self.max_step_m, dr / self.max_step_rad) - 1e-9)))
            for s in np.arange(1, n + 1) / n:
                T_sub = T if n == 1 else interpolate_poses(T_prev, T, s)
                res = kin.ik_local(T_sub, self.q_target)
                if not res.success:
                    # Restarts near the current arm posture only: a far solution would swing the arm.
                    res = kin.ik(T_sub, self.q_target, n_random=8, max_joint_jump=0.6)
                if not res.success:
                    return _report(
                        "ee_setpoints",
                        False,
                        errs,
                        message=(
                            f"set-point {i} unreachable from the current arm posture (IK misses by "
                            f"{res.position_error_m * 1000:.1f} mm / "
                            f"{math.degrees(res.rotation_error_rad):.1f} deg)"
                        ),
                    )
                errs.append(self.control_step(res.q, T_sub))
            T_prev = T
        return _report("ee_setpoints", True, errs)


def _report(
    kind: str,
    completed: bool,
    errs: list[tuple[float, float]],
    inner: StepReport | None = None,
    message: str = "",
) -> StepReport:
    e = np.array(errs, dtype=float).reshape(-1, 2)
    if inner is not None:
        e = np.concatenate([e, np.stack([inner.position_errors_m, inner.rotation_errors_rad], 1)])
    return StepReport(kind, completed, e[:, 0].copy(), e[:, 1].copy(), message)
