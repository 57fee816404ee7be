"""Scores shared by the benches and the showcase: pose errors against ground truth, clouds from meshes."""

from __future__ import annotations

import numpy as np

from nodtamp.geometry import pose_distance
from nodtamp.planning.refine import HALF_TURN_Z


def surface_cloud(instance, T_world_obj: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) points sampled on the instance's surface, in the world frame."""
    pts = np.asarray(instance.mesh().sample(n, seed=int(rng.integers(2**31))))
    return pts @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]


def grasp_error(T_pred: np.ndarray, T_gt: np.ndarray, symmetric: bool = True) -> tuple[float, float]:
    """(position error mm, angle error deg), the angle up to the gripper's half-turn symmetry.

    A parallel-jaw gripper is symmetric under a half turn about its approach axis: both poses grasp the same
    way, so grasp angle errors are taken to the nearer of the two (``symmetric=False``: the plain angle).
    """
    dt, da = pose_distance(T_pred, T_gt)
    if symmetric:
        da = min(da, pose_distance(T_pred, T_gt @ HALF_TURN_Z)[1])
    return float(dt * 1000), float(np.degrees(da))


def axis_tilt_deg(T_pred: np.ndarray, T_gt: np.ndarray, axis: int = 2) -> float:
    """Angle (deg) between the predicted and true directions of one body axis (e.g. a peg's axis)."""
    c = float(np.clip(T_pred[:3, axis] @ T_gt[:3, axis], -1.0, 1.0))
    return float(np.degrees(np.arccos(c)))
