"""Semantic-frame helpers: homogeneous poses ``T_obj_frame`` and Panda-convention grasp frames.

Grasp frames follow the Franka Panda hand: the frame origin is the tool centre point (TCP, midway between
the fingertips), its z-axis is the approach direction (palm -> fingers, into the object) and its y-axis is
the finger closing direction.
"""

from __future__ import annotations

import numpy as np


def pose(position: np.ndarray | tuple[float, float, float], rotation: np.ndarray | None = None) -> np.ndarray:
    """4x4 homogeneous transform from a (3,) position (metres) and an optional (3, 3) rotation."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = position
    return T


def grasp_pose(
    position: np.ndarray | tuple[float, float, float],
    approach: np.ndarray | tuple[float, float, float],
    closing: np.ndarray | tuple[float, float, float],
) -> np.ndarray:
    """Panda-convention TCP pose ``T_obj_tcp``: z-axis = approach, y-axis = closing, x = y cross z.

    ``closing`` is orthogonalised against ``approach`` so the rotation is always proper (det +1).
    """
    z = np.asarray(approach, dtype=np.float64)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=np.float64)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return pose(position, np.column_stack([x, y, z]))
