"""SE(3) toolkit in numpy: poses, quaternions (xyzw order, PyBullet's, named so), axis-angle.

Conventions
-----------
* A pose is a 4x4 homogeneous matrix ``T_a_b`` that maps coordinates in frame ``b`` to frame ``a``
  (``p_a = T_a_b @ p_b``); so ``T_world_ee`` is the end-effector pose in the world, and
  ``T_a_c = T_a_b @ T_b_c``.
* Quaternions are always ``(x, y, z, w)`` and every function that takes or returns one says
  ``quat_xyzw`` in its name. ``quat`` and ``-quat`` are the same rotation (see :func:`quat_xyzw_close`).
* Units are metres and radians.

The functions accept leading batch dimensions (``(..., 4, 4)``, ``(..., 4)``). The batched,
differentiable torch versions live in :mod:`nodtamp.geometry_torch`, so numpy-only callers never load torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nodtamp.errors import InvalidInputError

_EPS = 1e-12


def _check_shape(name: str, a: np.ndarray, tail: tuple[int, ...]) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[a.ndim - len(tail):] != tail or a.ndim < len(tail):
        raise InvalidInputError(name, f"array of shape {a.shape}", f"shape (..., {', '.join(map(str, tail))})")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(name, "an array containing NaN or inf", "finite values")
    return a


# ----------------------------------------------------------------------------------------- quaternions


def quat_xyzw_normalize(q_xyzw: np.ndarray) -> np.ndarray:
    """Unit quaternion(s) (..., 4) xyzw; raises on a zero quaternion."""
    quat = _check_shape("quat_xyzw", q_xyzw, (4,))
    n = np.linalg.norm(quat, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise InvalidInputError("quat_xyzw", "a zero-norm quaternion", "a non-zero quaternion (x, y, z, w)")
    return quat / n


def quat_xyzw_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) in xyzw order (normalised first)."""
    quat = quat_xyzw_normalize(q_xyzw)
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    R = np.empty(quat.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) xyzw with w >= 0 from rotation matrices (..., 3, 3).

    Uses the largest-diagonal branch (Shepperd's method) so it is stable for every rotation,
    including 180-degree ones where the trace formula divides by ~0.
    """
    R = _check_shape("R", R, (3, 3))
    batch = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    tr = m00 + m11 + m22
    # Four candidate solutions; each is well conditioned when its own 'diagonal' term is largest.
    s0 = np.sqrt(np.maximum(tr + 1.0, _EPS)) * 2
    s1 = np.sqrt(np.maximum(1.0 + m00 - m11 - m22, _EPS)) * 2
    s2 = np.sqrt(np.maximum(1.0 + m11 - m00 - m22, _EPS)) * 2
    s3 = np.sqrt(np.maximum(1.0 + m22 - m00 - m11, _EPS)) * 2
    cands = np.stack(
        [
            np.stack([(m21 - m12) / s0, (m02 - m20) / s0, (m10 - m01) / s0, 0.25 * s0], -1),
            np.stack([0.25 * s1, (m01 + m10) / s1, (m02 + m20) / s1, (m21 - m12) / s1], -1),
            np.stack([(m01 + m10) / s2, 0.25 * s2, (m12 + m21) / s2, (m02 - m20) / s2], -1),
            np.stack([(m02 + m20) / s3, (m12 + m21) / s3, 0.25 * s3, (m10 - m01) / s3], -1),
        ],
        1,
    )
    choice = np.argmax(np.stack([tr, m00, m11, m22], 1), axis=1)
    quat = cands[np.arange(m.shape[0]), choice]
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[quat[:, 3] < 0] *= -1
    return quat.reshape(batch + (4,))


def quat_xyzw_multiply(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray) -> np.ndarray:
    """Hamilton product q1 * q2 (rotation q2 first, then q1), xyzw, broadcasting (..., 4)."""
    a = np.asarray(q1_xyzw, dtype=float)
    b = np.asarray(q2_xyzw, dtype=float)
    x1, y1, z1, w1 = np.moveaxis(a, -1, 0)
    x2, y2, z2, w2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        ],
        axis=-1,
    )


def quat_xyzw_conjugate(q_xyzw: np.ndarray) -> np.ndarray:
    """Inverse of unit quaternion(s) (..., 4) xyzw."""
    quat = np.array(q_xyzw, dtype=float)
    quat[..., :3] *= -1
    return quat


def quat_xyzw_close(q1_xyzw: np.ndarray, q2_xyzw: np.ndarray, atol: float = 1e-6) -> bool:
    """True when the quaternions describe the same rotation: quat and -quat are equal."""
    a = quat_xyzw_normalize(q1_xyzw)
    b = quat_xyzw_normalize(q2_xyzw)
    d = np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    return bool(np.all(d <= atol))


def quat_xyzw_slerp(q0_xyzw: np.ndarray, q1_xyzw: np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc; s in [0, 1] (scalar or (...,))."""
    q0 = quat_xyzw_normalize(q0_xyzw)
    q1 = quat_xyzw_normalize(q1_xyzw)
    s = np.asarray(s, dtype=float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)  # shorter arc: quat and -quat are the same rotation
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-6
    w0 = np.where(small, 1 - s, np.sin((1 - s) * theta) / np.where(small, 1, sin_t))
    w1 = np.where(small, s, np.sin(s * theta) / np.where(small, 1, sin_t))
    quat = w0 * q0 + w1 * q1
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


# ----------------------------------------------------------------------------------------- axis-angle


def axis_angle_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation vectors (..., 3) (axis * angle, radians) to matrices (..., 3, 3)."""
    v = _check_shape("rotvec", rotvec, (3,))
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = skew(v)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    A = np.where(small, 1.0 - theta**2 / 6, np.sin(safe) / safe)
    B = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(safe)) / safe**2)
    return np.eye(3) + A * K + B * (K @ K)


def matrix_to_axis_angle(R: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) from matrices (..., 3, 3), via the quaternion (stable near pi)."""
    quat = matrix_to_quat_xyzw(R)
    xyz, w = quat[..., :3], quat[..., 3]
    n = np.linalg.norm(xyz, axis=-1)
    angle = 2 * np.arctan2(n, w)
    scale = np.where(n < 1e-12, 2.0, angle / np.where(n < 1e-12, 1.0, n))
    return xyz * scale[..., None]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices (..., 3, 3) with skew(a) @ b == cross(a, b)."""
    v = np.asarray(v, dtype=float)
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    return K


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (radians, (...,)) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    c = (np.trace(R, axis1=-2, axis2=-1) - 1) / 2
    return np.arccos(np.clip(c, -1.0, 1.0))


def rot_z(yaw: float) -> np.ndarray:
    """(3, 3) rotation about world z by ``yaw`` radians."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------------------- poses


def make_pose(R: np.ndarray | None = None, t: np.ndarray | None = None) -> np.ndarray:
    """4x4 pose from a rotation (..., 3, 3) and translation (..., 3) (either may be omitted)."""
    Rm = np.eye(3) if R is None else np.asarray(R, dtype=float)
    tv = np.zeros(3) if t is None else np.asarray(t, dtype=float)
    batch = np.broadcast_shapes(Rm.shape[:-2], tv.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = Rm
    T[..., :3, 3] = tv
    T[..., 3, 3] = 1.0
    return T


def pose_from_pos_quat_xyzw(position: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """4x4 pose(s) from positions (..., 3) and quaternions (..., 4) in xyzw order."""
    return make_pose(quat_xyzw_to_matrix(quat_xyzw), _check_shape("position", position, (3,)))


def pos_quat_xyzw_from_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(position (..., 3), quaternion xyzw (..., 4)) of pose(s) (..., 4, 4)."""
    T = _check_shape("T", T, (4, 4))
    return T[..., :3, 3].copy(), matrix_to_quat_xyzw(T[..., :3, :3])


def invert_pose(T_a_b: np.ndarray) -> np.ndarray:
    """T_b_a from T_a_b (..., 4, 4), using the rigid structure (R^T, -R^T t), not a general inverse."""
    T = np.asarray(T_a_b, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    return make_pose(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def compose(*poses: np.ndarray) -> np.ndarray:
    """T_1 @ T_2 @ ... (left to right), broadcasting batch dims: compose(T_a_b, T_b_c) = T_a_c."""
    if not poses:
        return np.eye(4)
    out = np.asarray(poses[0], dtype=float)
    for T in poses[1:]:
        out = out @ np.asarray(T, dtype=float)
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (N, 3) in frame b to frame a; T may be (4, 4) or batched (B, 4, 4) with points (B, N, 3)."""
    T = np.asarray(T_a_b, dtype=float)
    P = np.asarray(points_b, dtype=float)
    return np.einsum("...ij,...nj->...ni", T[..., :3, :3], P) + T[..., None, :3, 3]


def interpolate_poses(T0: np.ndarray, T1: np.ndarray, s: float | np.ndarray) -> np.ndarray:
    """Pose(s) between T0 (s=0) and T1 (s=1): linear in position, slerp in rotation.

    s: scalar or (K,) -> (4, 4) or (K, 4, 4).
    """
    s_arr = np.asarray(s, dtype=float)
    p0, q0 = pos_quat_xyzw_from_pose(T0)
    p1, q1 = pos_quat_xyzw_from_pose(T1)
    quat = quat_xyzw_slerp(np.broadcast_to(q0, s_arr.shape + (4,)), np.broadcast_to(q1, s_arr.shape + (4,)), s_arr)
    p = p0 + (p1 - p0) * s_arr[..., None]
    return pose_from_pos_quat_xyzw(p, quat)


def lifted(T: np.ndarray, dz: float) -> np.ndarray:
    """Pose (4, 4) moved by ``dz`` metres along the world (parent) z-axis, orientation kept."""
    out = np.array(T, dtype=float)
    out[2, 3] += dz
    return out


def backed_off(T: np.ndarray, distance: float) -> np.ndarray:
    """Pose (4, 4) moved ``distance`` metres back along its own z-axis (a TCP's approach direction)."""
    out = np.array(T, dtype=float)
    out[:3, 3] -= distance * out[:3, 2]
    return out


def pose_distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(translation distance in metres, rotation angle in radians) between poses (..., 4, 4)."""
    T_a, T_b = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    dt = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    dR = np.swapaxes(T_a[..., :3, :3], -1, -2) @ T_b[..., :3, :3]
    return dt, rotation_angle(dR)


def random_rotation(rng: np.random.Generator, size: int | None = None) -> np.ndarray:
    """Uniformly random rotation matrix (3, 3), or (size, 3, 3), from a normalised Gaussian quaternion."""
    shape = (4,) if size is None else (size, 4)
    quat = rng.normal(size=shape)
    return quat_xyzw_to_matrix(quat)


def random_pose(rng: np.random.Generator, translation_scale: float = 1.0, size: int | None = None) -> np.ndarray:
    """Uniform rotation, translation ~ U(-scale, scale)^3; (4, 4) or (size, 4, 4)."""
    R = random_rotation(rng, size)
    t = rng.uniform(-translation_scale, translation_scale, size=R.shape[:-2] + (3,))
    return make_pose(R, t)


@dataclass(frozen=True)
class Pose:
    """A rigid transform as a record. ``matrix`` (4, 4) maps child-frame coordinates to the parent frame.

    Use the ``T_parent_child`` naming for variables holding one: ``T_world_ee = Pose(...)``.
    """

    matrix: np.ndarray

    def __post_init__(self) -> None:
        M = _check_shape("Pose.matrix", self.matrix, (4, 4))
        if M.shape != (4, 4):
            raise InvalidInputError("Pose.matrix", f"shape {M.shape}", "a single (4, 4) matrix")
        R = M[:3, :3]
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
            raise InvalidInputError("Pose.matrix", "a non-rotation upper-left 3x3 block", "a proper rotation")
        M = M.copy()
        M.setflags(write=False)
        object.__setattr__(self, "matrix", M)

    @classmethod
    def identity(cls) -> Pose:
        return cls(np.eye(4))

    @classmethod
    def from_pos_quat_xyzw(cls, position: np.ndarray, quat_xyzw: np.ndarray) -> Pose:
        return cls(pose_from_pos_quat_xyzw(position, quat_xyzw))

    @property
    def position(self) -> np.ndarray:
        """(3,) translation in metres."""
        return self.matrix[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation matrix."""
        return self.matrix[:3, :3].copy()

    @property
    def quat_xyzw(self) -> np.ndarray:
        """(4,) unit quaternion, xyzw, w >= 0."""
        return matrix_to_quat_xyzw(self.matrix[:3, :3])

    def inverse(self) -> Pose:
        return Pose(invert_pose(self.matrix))

    def __matmul__(self, other: Pose) -> Pose:
        return Pose(self.matrix @ other.matrix)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points (N, 3) from the child frame to the parent frame."""
        return transform_points(self.matrix, points)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Pose) and np.array_equal(self.matrix, other.matrix)

    def __hash__(self) -> int:
        return hash(self.matrix.tobytes())
