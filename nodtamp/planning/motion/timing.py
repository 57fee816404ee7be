"""Time parametrisation of joint paths: waypoints (M, 7) -> one controller set-point per control step."""

from __future__ import annotations

import math

import numpy as np

from nodtamp.backend import JointPath
from nodtamp.errors import InvalidInputError
from nodtamp.planning.motion.records import _check_path

__all__ = ["to_joint_path"]


def to_joint_path(
    path: np.ndarray,
    max_joint_speed_rad_s: float = 1.0,
    control_hz: float = 20.0,
    *,
    max_joint_accel_rad_s2: float = 3.0,
) -> JointPath:
    """Time-parametrise joint waypoints into the set-points the backend's controller tracks, one per
    control step.

    The path (M, 7) is followed piecewise linearly at a path speed such that no joint exceeds
    ``max_joint_speed_rad_s`` (the segment length is the max-norm joint change), with smooth start and
    stop: the path speed ramps up and down along half a cosine over ``ramp = pi/2 * v / a`` seconds, so
    along a segment no joint accelerates faster than ``max_joint_accel_rad_s2``; short paths never reach
    full speed. The speed is not reduced at interior waypoints: the direction changes there within one
    control step (the planner's B-spline smoothing rounds its corners).
    Keep the speed within the controller's per-step limit (``nodtamp.sim.Controller``: 0.06 rad per
    step, 1.2 rad/s at 20 Hz), or it subdivides the steps itself.

    Returns: a ``JointPath`` with ceil(duration * control_hz) + 1 waypoints (K, 7), the first and last
    exactly the path's ends.
    """
    a = _check_path("path", path)
    for name, v in (
        ("max_joint_speed_rad_s", max_joint_speed_rad_s),
        ("control_hz", control_hz),
        ("max_joint_accel_rad_s2", max_joint_accel_rad_s2),
    ):
        if not (np.isfinite(v) and v > 0):
            raise InvalidInputError(name, v, "a finite value > 0")
    seg = np.abs(np.diff(a, axis=0)).max(axis=1) if len(a) > 1 else np.zeros(0)
    s_knots = np.concatenate([[0.0], np.cumsum(seg)])
    S = float(s_knots[-1])
    if S < 1e-9:
        return JointPath(a[:1])
    v = float(max_joint_speed_rad_s)
    ramp = math.pi / 2 * v / float(max_joint_accel_rad_s2)
    if S < v * ramp:  # no cruise phase: lower the peak speed, keep the acceleration bound
        v = math.sqrt(S * 2 * float(max_joint_accel_rad_s2) / math.pi)
        ramp = math.pi / 2 * v / float(max_joint_accel_rad_s2)
    duration = S / v + ramp
    n = max(1, math.ceil(duration * control_hz - 1e-9))
    t = np.minimum(np.arange(n + 1) / control_hz, duration)

    def up(tt: np.ndarray) -> np.ndarray:  # distance covered during the ramp-up after tt seconds
        return v * (tt / 2 - ramp / (2 * math.pi) * np.sin(math.pi * tt / ramp))

    s = np.where(
        t < ramp, up(np.minimum(t, ramp)), np.where(t > duration - ramp, S - up(np.clip(duration - t, 0, ramp)), 0.0)
    )
    cruise = (t >= ramp) & (t <= duration - ramp)
    s = np.where(cruise, v * ramp / 2 + v * (t - ramp), s)
    s = np.clip(s, 0.0, S)
    s[-1] = S
    q = np.stack([np.interp(s, s_knots, a[:, j]) for j in range(7)], axis=1)
    q[0], q[-1] = a[0], a[-1]
    return JointPath(q)
