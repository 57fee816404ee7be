"""The demonstrator's scripts: TCP waypoints from ground truth, minimum-jerk timing, human-like noise.

Each ``script_*`` function plays the human for one demo: it reads ground truth (semantic frames, object
poses, the object's actual pose in the hand after grasping) to script TCP waypoints, adds human-like
noise (a few mm and about a degree on grasp and placement poses, a slow wobble of ~1 mm along free
motions) and drives the backend's controller. ``nodtamp.tasks.demonstrator`` records them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nodtamp.backend import EESetpoints, GripperCommand, JointPath, Outcome, Step
from nodtamp.geometry import (
    axis_angle_to_matrix,
    backed_off,
    interpolate_poses,
    invert_pose,
    lifted,
    make_pose,
    rot_z,
)
from nodtamp.sim.kinematics import JOINT_LOWER, JOINT_UPPER, PandaKinematics
from nodtamp.skills.demo import GRIPPER_FORCE_N
from nodtamp.tasks.mug_insertion import mug_cabinet_pose, mug_cabinet_preinsert_offset
from nodtamp.tasks.scene import Scene
from nodtamp.tasks.tool_hang import frame_grasp_tcp, frame_stand_pose, hang_waypoints, tool_grasp_tcp, tool_hook_pose

__all__ = [
    "WaypointScript",
    "script_frame_stand",
    "script_mug_handle_cabinet",
    "script_mug_rim_bin",
    "script_tool_hang",
]


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` of phases ``tau`` in [0, 1]
    (zero velocity and acceleration at both ends)."""
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def _perturb(T: np.ndarray, rng: np.random.Generator, pos_sigma: float, rot_sigma_rad: float) -> np.ndarray:
    """T with a small random offset in its own frame (position metres, rotation radians, per axis)."""
    if pos_sigma <= 0 and rot_sigma_rad <= 0:
        return T.copy()
    dR = axis_angle_to_matrix(rng.normal(0.0, rot_sigma_rad, 3)) if rot_sigma_rad > 0 else np.eye(3)
    return T @ make_pose(dR, rng.normal(0.0, pos_sigma, 3) if pos_sigma > 0 else np.zeros(3))


class WaypointScript:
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


def script_mug_handle_cabinet(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    """Pick the mug by its handle, push it into the side-opening cabinet, let go and back out."""
    mug, cab = scene.object("mug").instance, scene.object("cabinet").instance
    world = backend.world
    s = WaypointScript(backend, rng, noise)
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


def script_mug_rim_bin(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    """Pick the mug by its rim from above and put it down upright in the bin."""
    mug, b = scene.object("mug").instance, scene.object("bin").instance
    world = backend.world
    s = WaypointScript(backend, rng, noise)
    G = _perturb(
        world.get_pose("mug") @ mug.frame("rim_grasp"), rng, 0.0015 * noise, math.radians(1.0) * noise
    )
    T_ee_mug = s.pick(G, "mug", lift_m=0.15)
    T_bin = world.get_pose("bin")
    # Mug upright over the bin's centre, keeping its current yaw relative to the bin; base 1 cm above
    # the floor when let go.
    yaw = math.atan2(world.get_pose("mug")[1, 0], world.get_pose("mug")[0, 0])
    c = T_bin[:3, 3] + T_bin[:3, :3] @ np.array([0.0, 0.0, b.floor + 0.01])
    T_goal = _perturb(make_pose(rot_z(yaw), c), rng, 0.003 * noise, math.radians(1.0) * noise)
    above = lifted(T_goal, b.size_z + 0.05)
    s.move_joint(above @ invert_pose(T_ee_mug), 3.0)
    s.move(T_goal @ invert_pose(T_ee_mug), 2.0, wobble_m=0.0)
    s.grip(False)
    s.move(lifted(T_goal @ invert_pose(T_ee_mug), 0.15), 2.0, wobble_m=0.0)
    return s.run(final=True)


def script_frame_stand(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    """Pick the frame and insert its peg into the stand's hole."""
    frame, stand = scene.object("frame").instance, scene.object("stand").instance
    world = backend.world
    s = WaypointScript(backend, rng, noise)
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


def script_tool_hang(backend: Any, scene: Scene, rng: np.random.Generator, noise: float) -> Outcome:
    """Pick the tool and thread its ring over the frame's hook until it rests on the arm."""
    tool, frame = scene.object("tool").instance, scene.object("frame").instance
    world = backend.world
    s = WaypointScript(backend, rng, noise)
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
