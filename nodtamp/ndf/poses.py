"""Pose families of ndf-optimize: the degrees of freedom searched, the fixed world axis, start poses.

``dof="se3"`` searches all six degrees of freedom; ``dof="xyz_yaw"`` a translation and one turn about a
fixed world axis applied to a reference pose, which keeps the query frame's tilt. Poses are (4, 4)
``T_world_query`` in metres; angles in radians.
"""

from __future__ import annotations

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix, random_rotation

ROTATIONS = ("axis_angle", "6d")
DOFS = ("se3", "xyz_yaw")
WORLD_UP = (0.0, 0.0, 1.0)


def check_dof(dof: str) -> None:
    if dof not in DOFS:
        raise UnknownNameError("pose family (dof)", dof, DOFS)


def unit_axis(axis) -> np.ndarray:
    a = np.asarray(axis, dtype=float).reshape(3)
    n = float(np.linalg.norm(a))
    if not np.isfinite(n) or n < 1e-9:
        raise InvalidInputError("axis", axis, "a non-zero 3-vector (the fixed world axis)")
    return a / n


def random_start_poses(cloud: np.ndarray, n: int, rng: np.random.Generator, spread: float | None = None) -> np.ndarray:
    """(n, 4, 4) uniform rotations, positions around the cloud (Gaussian, std = half its extent)."""
    cloud = np.asarray(cloud, dtype=float)
    centre = cloud.mean(0)
    if spread is None:
        spread = 0.5 * float(np.max(cloud.max(0) - cloud.min(0)))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :3] = random_rotation(rng, n)
    T[:, :3, 3] = centre + rng.normal(scale=spread / 2, size=(n, 3))
    return T


def yaw_start_poses(cloud: np.ndarray, reference_pose: np.ndarray, n: int, rng: np.random.Generator,
                    axis=WORLD_UP, spread: float | None = None, yaw_window: float | None = None) -> np.ndarray:
    """(n, 4, 4) ``reference_pose`` turned about the world ``axis`` through the cloud's mean.

    Angles evenly spaced over the full turn with a random offset (``yaw_window`` radians: evenly over
    [-yaw_window, yaw_window] instead, for a reference that already has the right heading); positions
    jittered (Gaussian, std = half of ``spread``, default a tenth of the cloud's extent). The starts of
    ``dof="xyz_yaw"``.
    """
    cloud = np.asarray(cloud, dtype=float)
    centre = cloud.mean(0)
    if spread is None:
        spread = 0.1 * float(np.max(cloud.max(0) - cloud.min(0)))
    a = unit_axis(axis)
    T_ref = np.asarray(reference_pose, dtype=float).reshape(4, 4)
    if yaw_window is None:
        thetas = 2 * np.pi * (rng.uniform() + np.arange(n)) / n
    else:
        thetas = np.linspace(-yaw_window, yaw_window, n) if n > 1 else np.zeros(1)
    T = np.tile(np.eye(4), (n, 1, 1))
    for i, th in enumerate(thetas):
        Rz = axis_angle_to_matrix(th * a)
        T[i, :3, :3] = Rz @ T_ref[:3, :3]
        T[i, :3, 3] = centre + Rz @ (T_ref[:3, 3] - centre)
    T[:, :3, 3] += rng.normal(scale=spread / 2, size=(n, 3))
    return T


def yaw_offsets(poses: np.ndarray, reference_pose: np.ndarray, axis=WORLD_UP) -> np.ndarray:
    """(S,) angles (rad, in (-pi, pi]) of the rotations R_i R_ref^T about the world ``axis``: how far each
    pose (S, 4, 4) has turned from the reference's heading (exact for the ``xyz_yaw`` family)."""
    a = unit_axis(axis)
    # a unit vector perpendicular to the axis, and where each relative rotation takes it
    u = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    R_rel = np.asarray(poses, dtype=float)[:, :3, :3] @ np.asarray(reference_pose, dtype=float)[:3, :3].T
    v = R_rel @ u
    return np.arctan2(np.cross(u, v) @ a, v @ u)
