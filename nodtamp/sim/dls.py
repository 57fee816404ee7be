"""Damped-least-squares IK of the Panda in a compiled loop (numba): the inner loop of
:meth:`nodtamp.sim.kinematics.PandaKinematics.ik` and ``ik_local``.

The same iteration as the numpy reference (``PandaKinematics._dls(..., reference=True)``), start by start:
forward kinematics and the TCP Jacobian, the pose error (translation, and the rotation vector of
``R_target R^T`` by way of its quaternion), damping that grows with the error, an active set that locks a
joint at a limit the step would push further (up to three passes), a joint step of at most 0.4 rad, and the
joints clipped to their limits. A start stops when it converges or stalls (its residual still above
``stall_ratio`` of what it was ``stall_window`` iterations before). Each start is independent of the others
(the numpy batch only drops the ones that stopped), so the loop runs one start at a time and pays for no
array set-up per iteration; the answers agree with the reference to float round-off
(``tests/test_kinematics.py``). Units: metres and radians; poses (4, 4); joints (7,).
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["dls_starts"]

_QUAT_EPS = 1e-12  # as nodtamp.geometry.matrix_to_quat_xyzw


@numba.njit(cache=True)
def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) of a rotation matrix (3, 3): Shepperd's quaternion (largest diagonal term),
    w >= 0, then 2 atan2(|xyz|, w) along xyz (as ``nodtamp.geometry.matrix_to_axis_angle``)."""
    m00, m01, m02 = R[0, 0], R[0, 1], R[0, 2]
    m10, m11, m12 = R[1, 0], R[1, 1], R[1, 2]
    m20, m21, m22 = R[2, 0], R[2, 1], R[2, 2]
    tr = m00 + m11 + m22
    q = np.empty(4)
    choice, best = 0, tr
    if m00 > best:
        choice, best = 1, m00
    if m11 > best:
        choice, best = 2, m11
    if m22 > best:
        choice = 3
    if choice == 0:
        s = math.sqrt(max(tr + 1.0, _QUAT_EPS)) * 2
        q[0], q[1], q[2], q[3] = (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s
    elif choice == 1:
        s = math.sqrt(max(1.0 + m00 - m11 - m22, _QUAT_EPS)) * 2
        q[0], q[1], q[2], q[3] = 0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s
    elif choice == 2:
        s = math.sqrt(max(1.0 + m11 - m00 - m22, _QUAT_EPS)) * 2
        q[0], q[1], q[2], q[3] = (m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s
    else:
        s = math.sqrt(max(1.0 + m22 - m00 - m11, _QUAT_EPS)) * 2
        q[0], q[1], q[2], q[3] = (m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s
    q /= math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0:
        q *= -1.0
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2])
    scale = 2.0 if n < 1e-12 else 2 * math.atan2(n, q[3]) / n
    return q[:3] * scale


@numba.njit(cache=True)
def _tcp_and_jacobian(q: np.ndarray, T_base: np.ndarray, origins: np.ndarray, T_link7_hand: np.ndarray,
                      T_hand_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose (4, 4) and world Jacobian (6, 7) at joints ``q`` (7,)."""
    T = T_base.copy()
    z = np.empty((7, 3))
    p = np.empty((7, 3))
    for i in range(7):
        T = T @ origins[i]
        z[i] = T[:3, 2]
        p[i] = T[:3, 3]
        c, s = math.cos(q[i]), math.sin(q[i])
        x = T[:, 0].copy()
        y = T[:, 1].copy()
        T[:, 0] = c * x + s * y
        T[:, 1] = c * y - s * x
    T_tcp = (T @ T_link7_hand) @ T_hand_tcp
    J = np.empty((6, 7))
    for i in range(7):
        d = T_tcp[:3, 3] - p[i]
        J[0, i] = z[i, 1] * d[2] - z[i, 2] * d[1]
        J[1, i] = z[i, 2] * d[0] - z[i, 0] * d[2]
        J[2, i] = z[i, 0] * d[1] - z[i, 1] * d[0]
        J[3:, i] = z[i]
    return T_tcp, J


@numba.njit(cache=True)
def _damped_step(J: np.ndarray, free: np.ndarray, e: np.ndarray, lam2: float) -> np.ndarray:
    """dq (7,) = Jf^T (Jf Jf^T + lam2 I)^-1 e for the Jacobian ``J`` (6, 7) with the locked joints' columns
    zeroed (``free`` (7,) 0 or 1), by a Cholesky factorisation of the 6 x 6 system (positive definite)."""
    A = np.empty((6, 6))
    for r in range(6):
        for c in range(r + 1):
            acc = 0.0
            for j in range(7):
                acc += J[r, j] * J[c, j] * free[j]
            A[r, c] = acc
        A[r, r] += lam2
    L = np.zeros((6, 6))
    for r in range(6):
        for c in range(r + 1):
            acc = A[r, c]
            for k in range(c):
                acc -= L[r, k] * L[c, k]
            L[r, c] = math.sqrt(acc) if r == c else acc / L[c, c]
    y = np.empty(6)
    for r in range(6):
        acc = e[r]
        for k in range(r):
            acc -= L[r, k] * y[k]
        y[r] = acc / L[r, r]
    x = np.empty(6)
    for r in range(5, -1, -1):
        acc = y[r]
        for k in range(r + 1, 6):
            acc -= L[k, r] * x[k]
        x[r] = acc / L[r, r]
    dq = np.empty(7)
    for j in range(7):
        acc = 0.0
        for r in range(6):
            acc += J[r, j] * x[r]
        dq[j] = acc * free[j]
    return dq


@numba.njit(cache=True)
def dls_starts(T_target: np.ndarray, q0: np.ndarray, lower: np.ndarray, upper: np.ndarray, T_base: np.ndarray,
               origins: np.ndarray, T_link7_hand: np.ndarray, T_hand_tcp: np.ndarray, iters: int, tol_pos: float,
               tol_rot: float,
               stall_window: int, stall_ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Damped least squares toward the TCP pose ``T_target`` (4, 4) from every start of ``q0`` (B, 7); returns
    the joints (B, 7) and each start's last position and rotation errors (B,) (inf where ``iters`` is 0).
    ``origins`` (7, 4, 4): each joint's fixed origin transform; ``T_link7_hand``, ``T_hand_tcp``: link 7 to
    the hand, the hand to the TCP."""
    B = q0.shape[0]
    q = np.empty_like(q0)
    ep_n = np.full(B, np.inf)
    er_n = np.full(B, np.inf)
    residual = np.empty(max(iters, 1))
    for b in range(B):
        qb = np.minimum(np.maximum(q0[b], lower), upper)
        for it in range(iters):
            T, J = _tcp_and_jacobian(qb, T_base, origins, T_link7_hand, T_hand_tcp)
            e = np.empty(6)
            e[:3] = T_target[:3, 3] - T[:3, 3]
            e[3:] = _rotation_vector(np.ascontiguousarray(T_target[:3, :3]) @ np.ascontiguousarray(T[:3, :3].T))
            ep = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            er = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
            ep_n[b], er_n[b] = ep, er
            residual[it] = ep + 0.2 * er
            if ep <= tol_pos and er <= tol_rot:
                break
            if it >= stall_window and not residual[it] <= stall_ratio * residual[it - stall_window]:
                break
            # Damping grows with the error: large steps far away (robust), Gauss-Newton near the goal.
            lam2 = (0.02 + 0.2 * min(ep + 0.2 * er, 1.0)) ** 2
            free = np.ones(7)
            dq = np.zeros(7)
            for _pass in range(3):
                # Active set: a joint at a limit that the step would push further is locked (its column
                # removed) and the step re-solved with the other joints.
                dq = _damped_step(J, free, e, lam2)
                blocked = False
                for j in range(7):
                    at_lower = qb[j] <= lower[j] + 1e-9 and dq[j] < 0
                    at_upper = qb[j] >= upper[j] - 1e-9 and dq[j] > 0
                    if free[j] and (at_lower or at_upper):
                        free[j] = 0.0
                        blocked = True
                if not blocked:
                    break
            # Limit the joint step so the linearisation stays valid.
            scale = min(1.0, 0.4 / max(np.abs(dq).max(), 1e-12))
            qb = np.minimum(np.maximum(qb + dq * scale, lower), upper)
        q[b] = qb
    return q, ep_n, er_n
