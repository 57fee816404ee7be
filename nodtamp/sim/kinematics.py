"""Franka Panda kinematics in numpy: forward kinematics, geometric Jacobian and batched multi-start IK.

The chain is taken joint by joint from pybullet_data's ``franka_panda/panda.urdf`` (the same model
``PandaRobot`` simulates; ``tests/test_sim.py`` checks the two agree to 1e-9 m), so planners can run IK
without a physics client and with many seeds in one batch.

TCP (tool centre point), the "ee" of ``T_world_ee``: on the hand's z-axis, ``TCP_OFFSET_M = 0.1034`` m
from the ``panda_hand`` frame origin (the flange), which is Franka's documented TCP. It lies on the
fingertip pads: the fingers' flat inner faces span 0.0944-0.1122 m from the flange (finger joint origin
0.0584 m + the pad's 0.036-0.054 m in the finger mesh), so the TCP is 2 mm behind their middle and the
fingertips reach 8.8 mm beyond the TCP along the approach. The TCP axes are the hand's: z = approach
(palm -> fingertips), y = finger closing direction (``panda_finger_joint1`` slides along +y),
x = y cross z. This is the convention of the grasp frames in ``nodtamp.shapes``.

Joint limits are the Panda's real (datasheet) limits, the URDF's ``safety_controller`` soft limits,
which lie inside the URDF's hard limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nodtamp.errors import InvalidInputError, NodTampError
from nodtamp.geometry import matrix_to_axis_angle, pos_quat_xyzw_from_pose
from nodtamp.sim.dls import dls_starts

__all__ = [
    "HOME_JOINTS",
    "JOINT_LOWER",
    "JOINT_UPPER",
    "FINGERTIP_BEYOND_TCP_M",
    "TCP_OFFSET_M",
    "T_HAND_TCP",
    "IKResult",
    "UnreachablePoseError",
    "PandaKinematics",
]

TCP_OFFSET_M = 0.1034
# The fingertips reach this far beyond the TCP along the approach axis (finger pads end 0.1122 m from
# the flange).
FINGERTIP_BEYOND_TCP_M = 0.0088
T_HAND_TCP = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, TCP_OFFSET_M], [0.0, 0.0, 0.0, 1.0]]
)
T_HAND_TCP.setflags(write=False)

JOINT_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
JOINT_UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
# Arm above the table, TCP pointing down about 0.5 m in front of the base.
HOME_JOINTS = np.array([0.0, -0.35, 0.0, -2.3, 0.0, 1.95, math.pi / 4])
for _a in (JOINT_LOWER, JOINT_UPPER, HOME_JOINTS):
    _a.setflags(write=False)

# URDF joint origins (parent link -> joint frame), (xyz, rpy); every arm joint rotates about its z-axis.
_JOINT_ORIGINS = (
    ((0.0, 0.0, 0.333), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (-math.pi / 2, 0.0, 0.0)),
    ((0.0, -0.316, 0.0), (math.pi / 2, 0.0, 0.0)),
    ((0.0825, 0.0, 0.0), (math.pi / 2, 0.0, 0.0)),
    ((-0.0825, 0.384, 0.0), (-math.pi / 2, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (math.pi / 2, 0.0, 0.0)),
    ((0.088, 0.0, 0.0), (math.pi / 2, 0.0, 0.0)),
)
# link7 -> link8 (flange, +0.107 z) -> panda_hand (yaw -45 deg).
_FLANGE_Z = 0.107
_HAND_YAW = -math.pi / 4


def _rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _fixed(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rpy_matrix(*rpy)
    T[:3, 3] = xyz
    return T


_T_ORIGINS = np.stack([_fixed(xyz, rpy) for xyz, rpy in _JOINT_ORIGINS])
_T_LINK7_HAND = _fixed((0.0, 0.0, _FLANGE_Z), (0.0, 0.0, 0.0)) @ _fixed(
    (0.0, 0.0, 0.0), (0.0, 0.0, _HAND_YAW)
)


class UnreachablePoseError(NodTampError, ValueError):
    """No joint configuration within the joint limits puts the TCP at the requested pose."""

    def __init__(
        self,
        name: str,
        T_world_ee: np.ndarray,
        position_error_m: float,
        rotation_error_rad: float,
        n_starts: int,
    ):
        p, q = pos_quat_xyzw_from_pose(np.asarray(T_world_ee, dtype=float))
        self.input_name, self.T_world_ee = name, np.asarray(T_world_ee, dtype=float)
        super().__init__(
            f"unreachable {name}: position {np.round(p, 4).tolist()} m, quat_xyzw {np.round(q, 4).tolist()}; "
            f"best of {n_starts} IK starts misses by {position_error_m * 1000:.1f} mm / "
            f"{math.degrees(rotation_error_rad):.1f} deg; expected a TCP pose within the Panda's reach "
            f"(about 0.85 m from the shoulder at (0, 0, 0.333) of the robot base) with joints inside "
            f"[{np.round(JOINT_LOWER, 3).tolist()}, {np.round(JOINT_UPPER, 3).tolist()}] rad"
        )


@dataclass(frozen=True, eq=False)
class IKResult:
    """Outcome of one IK query.

    Fields:
        q: (7,) joint angles (radians) of the best start, within the joint limits.
        position_error_m, rotation_error_rad: its residual TCP error.
        success: residuals within the requested tolerances.
        n_starts: number of starts tried.
    """

    q: np.ndarray
    position_error_m: float
    rotation_error_rad: float
    success: bool
    n_starts: int


# A DLS start is dropped as stalled when its residual is still above this fraction of what it was this many
# iterations before.
_STALL_WINDOW = 20
_STALL_RATIO = 0.9


class PandaKinematics:
    """Forward kinematics, Jacobians and IK of the Panda arm relative to its base frame ``T_world_base``.

    Args:
        T_world_base: (4, 4) pose of ``panda_link0`` in the world (default identity).
        lower, upper: (7,) joint limits in radians (default: the Panda's real limits).
    """

    def __init__(
        self,
        T_world_base: np.ndarray | None = None,
        lower: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ):
        self.T_world_base = np.eye(4) if T_world_base is None else np.array(T_world_base, dtype=float)
        self.lower = np.array(JOINT_LOWER if lower is None else lower, dtype=float)
        self.upper = np.array(JOINT_UPPER if upper is None else upper, dtype=float)

    # --------------------------------------------------------------------------------------------- FK

    def _chain(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint frames (B, 7, 4, 4) (after each joint's origin, before its rotation) and hand (B, 4, 4)."""
        B = q.shape[0]
        T = np.broadcast_to(self.T_world_base, (B, 4, 4)).copy()
        frames = np.empty((B, 7, 4, 4))
        c, s = np.cos(q), np.sin(q)
        for i in range(7):
            T = T @ _T_ORIGINS[i]
            frames[:, i] = T
            # T @ R_z(q_i) only mixes the first two columns: x' = c x + s y, y' = c y - s x.
            x, y = T[:, :, 0].copy(), T[:, :, 1]
            ci, si = c[:, i, None], s[:, i, None]
            T[:, :, 0] = ci * x + si * y
            T[:, :, 1] = ci * y - si * x
        return frames, T @ _T_LINK7_HAND

    def _check_q(self, q: object) -> tuple[np.ndarray, bool]:
        a = np.asarray(q, dtype=float)
        single = a.ndim == 1
        a2 = a[None] if single else a
        if a2.ndim != 2 or a2.shape[1] != 7 or not np.all(np.isfinite(a2)):
            raise InvalidInputError(
                "q", f"array of shape {a.shape}", "finite joint angles of shape (7,) or (B, 7)"
            )
        return a2, single

    def hand_pose(self, q: np.ndarray) -> np.ndarray:
        """``T_world_hand`` (4, 4) or (B, 4, 4) of ``panda_hand`` for joints (7,) or (B, 7)."""
        a, single = self._check_q(q)
        T = self._chain(a)[1]
        return T[0] if single else T

    def fk(self, q: np.ndarray) -> np.ndarray:
        """``T_world_ee`` (TCP) (4, 4) or (B, 4, 4) for joints (7,) or (B, 7) in radians."""
        a, single = self._check_q(q)
        T = self._chain(a)[1] @ T_HAND_TCP
        return T[0] if single else T

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """TCP Jacobian (6, 7) or (B, 6, 7) in the world frame; rows (v_x, v_y, v_z, w_x, w_y, w_z)."""
        a, single = self._check_q(q)
        J = self._fk_jacobian(a)[1]
        return J[0] if single else J

    def _fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        frames, T_hand = self._chain(q)
        T_tcp = T_hand @ T_HAND_TCP
        z = frames[:, :, :3, 2]  # (B, 7, 3) joint axes in the world
        p = frames[:, :, :3, 3]
        J = np.empty((q.shape[0], 6, 7))
        J[:, :3] = np.swapaxes(np.cross(z, T_tcp[:, None, :3, 3] - p), 1, 2)
        J[:, 3:] = np.swapaxes(z, 1, 2)
        return T_tcp, J

    def within_limits(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        a, _ = self._check_q(q)
        return bool(np.all(a >= self.lower - tol) and np.all(a <= self.upper + tol))

    # --------------------------------------------------------------------------------------------- IK

    def _dls(
        self, T_target: np.ndarray, q0: np.ndarray, iters: int, tol_pos: float, tol_rot: float,
        reference: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Damped least squares from every start in q0 (B, 7); returns q, position and rotation errors.

        In a compiled loop (:func:`nodtamp.sim.dls.dls_starts`), start by start; ``reference=True``: the numpy
        batch below (the original, kept to check the compiled loop against; the same answers to round-off).

        Converged starts are frozen and dropped from the batch, and so are stalled ones: a start whose
        residual ``|e_p| + 0.2 |e_r|`` is still above ``_STALL_RATIO`` times what it was ``_STALL_WINDOW``
        iterations before (stuck at a joint limit or a singularity; converging ones shrink it several-fold in
        that many). Late iterations only pay for the starts still moving (``tests/test_kinematics.py``: the same
        targets reached with and without the rule)."""
        if not reference:
            return dls_starts(np.ascontiguousarray(T_target, dtype=float), np.ascontiguousarray(q0, dtype=float),
                              self.lower, self.upper, self.T_world_base, _T_ORIGINS, _T_LINK7_HAND, T_HAND_TCP,
                              int(iters), float(tol_pos), float(tol_rot), _STALL_WINDOW, _STALL_RATIO)
        q = np.clip(q0, self.lower, self.upper)
        B = q.shape[0]
        ep_n = np.full(B, np.inf)
        er_n = np.full(B, np.inf)
        residual = np.full((iters, B), np.inf)
        active = np.arange(B)
        for it in range(iters):
            qa = q[active]
            T, J = self._fk_jacobian(qa)
            e = np.empty((len(active), 6))
            e[:, :3] = T_target[:3, 3] - T[:, :3, 3]
            e[:, 3:] = matrix_to_axis_angle(T_target[:3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2))
            ep = np.linalg.norm(e[:, :3], axis=1)
            er = np.linalg.norm(e[:, 3:], axis=1)
            ep_n[active], er_n[active] = ep, er
            residual[it, active] = ep + 0.2 * er
            done = (ep <= tol_pos) & (er <= tol_rot)
            if done.all():
                break
            keep = ~done
            if it >= _STALL_WINDOW:
                keep &= residual[it, active] <= _STALL_RATIO * residual[it - _STALL_WINDOW, active]
                if not keep.any():
                    break
            active, qa, J, e, ep, er = active[keep], qa[keep], J[keep], e[keep], ep[keep], er[keep]
            # Damping grows with the error: large steps far away (robust), Gauss-Newton near the goal.
            lam2 = (0.02 + 0.2 * np.minimum(ep + 0.2 * er, 1.0)) ** 2
            free = np.ones((len(active), 7), dtype=bool)
            for _pass in range(3):
                # Active set: a joint at a limit that the step would push further is locked (its column
                # removed) and the step re-solved with the other joints; plain clamping would stall there.
                Jf = J * free[:, None, :]
                JJt = Jf @ np.swapaxes(Jf, 1, 2) + lam2[:, None, None] * np.eye(6)
                dq = np.einsum("bji,bj->bi", Jf, np.linalg.solve(JJt, e[..., None])[..., 0])
                blocked = free & (
                    ((qa <= self.lower + 1e-9) & (dq < 0)) | ((qa >= self.upper - 1e-9) & (dq > 0))
                )
                if not blocked.any():
                    break
                free &= ~blocked
            # Limit the joint step so the linearisation stays valid.
            scale = np.minimum(1.0, 0.4 / np.maximum(np.abs(dq).max(axis=1), 1e-12))
            q[active] = np.clip(qa + dq * scale[:, None], self.lower, self.upper)
        return q, ep_n, er_n

    def ik(
        self,
        T_world_ee: np.ndarray,
        q_seed: np.ndarray | None = None,
        *,
        n_random: int = 15,
        rng: np.random.Generator | None = None,
        tol_pos: float = 1e-4,
        tol_rot: float = 1e-3,
        iters: int = 150,
        max_joint_jump: float | None = None,
    ) -> IKResult:
        """Multi-start damped-least-squares IK for the TCP pose ``T_world_ee`` (4, 4).

        Starts: ``q_seed`` (default ``HOME_JOINTS``), ``HOME_JOINTS`` and ``n_random`` uniform samples within
        the limits (``rng``, default seed 0), all solved in one batch. Of the starts that converge to
        ``tol_pos`` metres and ``tol_rot`` radians, the one closest to ``q_seed`` in joint space is returned;
        otherwise the one with the smallest residual (``success=False``). With ``max_joint_jump`` set,
        solutions further than that (max-norm, radians) from the seed do not count as converged.
        """
        T_target = _check_pose("T_world_ee", T_world_ee)
        seed = HOME_JOINTS if q_seed is None else self._check_q(q_seed)[0][0]
        rng = np.random.default_rng(0) if rng is None else rng
        starts = [seed[None], HOME_JOINTS[None]]
        if n_random > 0:
            starts.append(rng.uniform(self.lower, self.upper, size=(n_random, 7)))
        q0 = np.concatenate(starts)
        q, ep, er = self._dls(T_target, q0, iters, tol_pos, tol_rot)
        ok = (ep <= tol_pos) & (er <= tol_rot)
        if max_joint_jump is not None:
            ok &= np.abs(q - seed).max(axis=1) <= max_joint_jump
        if ok.any():
            idx = np.flatnonzero(ok)
            best = idx[np.argmin(np.linalg.norm(q[idx] - seed, axis=1))]
        else:
            best = int(np.argmin(ep + 0.1 * er))
        return IKResult(q[best].copy(), float(ep[best]), float(er[best]), bool(ok[best]), len(q0))

    def ik_local(
        self,
        T_world_ee: np.ndarray,
        q_seed: np.ndarray,
        *,
        tol_pos: float = 1e-4,
        tol_rot: float = 1e-3,
        iters: int = 30,
    ) -> IKResult:
        """Single-start IK from ``q_seed`` (for tracking a continuous path: the solution stays near it)."""
        T_target = _check_pose("T_world_ee", T_world_ee)
        q, ep, er = self._dls(T_target, self._check_q(q_seed)[0][:1], iters, tol_pos, tol_rot)
        ok = bool(ep[0] <= tol_pos and er[0] <= tol_rot)
        return IKResult(q[0].copy(), float(ep[0]), float(er[0]), ok, 1)

    def solve(
        self, T_world_ee: np.ndarray, q_seed: np.ndarray | None = None, **kwargs: object
    ) -> np.ndarray | None:
        """Joints (7,) putting the TCP at ``T_world_ee`` (see :meth:`ik`), or None when unreachable."""
        res = self.ik(T_world_ee, q_seed, **kwargs)  # type: ignore[arg-type]
        return res.q if res.success else None

    def ik_or_raise(
        self, T_world_ee: np.ndarray, q_seed: np.ndarray | None = None, **kwargs: object
    ) -> np.ndarray:
        """Like :meth:`ik` but returns q (7,) only and raises UnreachablePoseError if it does not converge."""
        res = self.ik(T_world_ee, q_seed, **kwargs)  # type: ignore[arg-type]
        if not res.success:
            raise UnreachablePoseError(
                "T_world_ee", T_world_ee, res.position_error_m, res.rotation_error_rad, res.n_starts
            )
        return res.q


def _check_pose(name: str, T: object) -> np.ndarray:
    from nodtamp.backend import check_pose_array

    a = check_pose_array(name, T)
    if a.shape != (4, 4):
        raise InvalidInputError(name, f"array of shape {a.shape}", "one (4, 4) pose")
    return a
