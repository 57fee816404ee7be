"""Records of motion queries: results, attachments, colliding pairs, and joint paths (M, 7).

A joint path is an (M, 7) array of Panda arm joint waypoints in radians, followed piecewise linearly;
its resolution is the L2 norm over the joints, the metric of the planner's motion checks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from nodtamp.backend import check_pose_array
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import invert_pose
from nodtamp.sim.kinematics import T_HAND_TCP

__all__ = [
    "DEFAULT_RESOLUTION_RAD",
    "SCENE_ATTACHMENT",
    "Attachment",
    "CollisionPair",
    "MotionResult",
    "interpolate_path",
]

DEFAULT_RESOLUTION_RAD = 0.02
# The final re-check of a planned path runs at this fraction of the motion validator's step.
_FINAL_CHECK_FRACTION = 0.5
_NO_PATH = np.zeros((0, 7))
_NO_PATH.setflags(write=False)


class _SceneAttachment:
    """Sentinel: use the scene's current attachment (set by :meth:`PlanningScene.attach`)."""

    def __repr__(self) -> str:
        return "SCENE_ATTACHMENT"


SCENE_ATTACHMENT = _SceneAttachment()


@dataclass(frozen=True, eq=False)
class Attachment:
    """An object held in the hand.

    Fields:
        name: the scene object.
        T_hand_obj: (4, 4) its object frame in the ``panda_hand`` frame (constant while held).
    """

    name: str
    T_hand_obj: np.ndarray

    def __post_init__(self) -> None:
        T = np.array(check_pose_array("Attachment.T_hand_obj", self.T_hand_obj), dtype=float)
        if T.shape != (4, 4):
            raise InvalidInputError("Attachment.T_hand_obj", f"array of shape {T.shape}", "one (4, 4) pose")
        T.setflags(write=False)
        object.__setattr__(self, "T_hand_obj", T)

    @property
    def T_ee_obj(self) -> np.ndarray:
        """(4, 4) the object frame in the TCP frame."""
        return invert_pose(T_HAND_TCP) @ self.T_hand_obj


@dataclass(frozen=True)
class CollisionPair:
    """One colliding pair within the query margin.

    Fields:
        a: a robot link (``"panda_hand"``, ...) or ``"held:<name>"`` for the held object.
        b: an object name, ``"table"``, or a robot link (self-collision / held object against the arm).
        distance_m: signed distance (negative = penetration).
    """

    a: str
    b: str
    distance_m: float

    def __str__(self) -> str:
        return f"{self.a}-{self.b} ({self.distance_m * 1000:+.1f} mm)"


def _describe(pairs: Sequence[CollisionPair], limit: int = 4) -> str:
    """``"with <objects>: <pairs>"`` for a failure message (the objects hit, then up to ``limit`` pairs)."""
    objects = []
    for pr in pairs:
        for side in (pr.b, pr.a):
            if not side.startswith("panda_") and side not in objects:
                objects.append(side)
    what = ", ".join(objects) if objects else "itself (self-collision)"
    detail = ", ".join(str(pr) for pr in pairs[:limit]) + (", ..." if len(pairs) > limit else "")
    return f"with {what}: {detail}"


@dataclass(frozen=True, eq=False)
class MotionResult:
    """Outcome of a motion query.

    Fields:
        success: a collision-free path was found.
        path: (M, 7) joint waypoints in radians from start to goal (piecewise linear; (0, 7) on failure).
        planning_time_s: wall-clock seconds of the whole query.
        n_validity_checks: configurations collision-checked (planner, simplifier and final re-check).
        message: why it failed (e.g. ``"start in collision with bin: panda_hand-bin (-4.0 mm)"``) or how
            it succeeded (``"straight line"``, ``"RRTConnect, 12 -> 4 waypoints"``).
        goal_index: which goal of the query the path reaches (-1 on failure).
        timings: seconds per stage (``"solve_s"``, ``"simplify_s"``, ``"check_s"``, ``"ik_s"``).
    """

    success: bool
    path: np.ndarray
    planning_time_s: float
    n_validity_checks: int
    message: str = ""
    goal_index: int = -1
    timings: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = np.array(self.path, dtype=float).reshape(-1, 7)
        a.setflags(write=False)
        object.__setattr__(self, "path", a)

    def interpolated(self, max_step_rad: float = DEFAULT_RESOLUTION_RAD) -> np.ndarray:
        """(N, 7) the path subdivided so consecutive configurations are at most ``max_step_rad`` apart (L2)."""
        return interpolate_path(self.path, max_step_rad) if len(self.path) else self.path


# ------------------------------------------------------------------------------------------------ paths


def interpolate_path(path: np.ndarray, max_step_rad: float = DEFAULT_RESOLUTION_RAD) -> np.ndarray:
    """(N, 7) ``path`` (M, 7) with every segment subdivided so consecutive configurations are at most
    ``max_step_rad`` apart (L2 norm over the joints, the metric of the planner's motion checks)."""
    a = _check_path("path", path)
    if not (np.isfinite(max_step_rad) and max_step_rad > 0):
        raise InvalidInputError("max_step_rad", max_step_rad, "a step > 0 (radians)")
    out = [a[:1]]
    for q0, q1 in zip(a[:-1], a[1:], strict=True):
        n = max(1, math.ceil(np.linalg.norm(q1 - q0) / max_step_rad))
        s = np.arange(1, n + 1)[:, None] / n
        out.append(q0 + s * (q1 - q0))
    return np.concatenate(out)


def _check_path(name: str, path: object) -> np.ndarray:
    """``path`` as a float (M, 7) array, M >= 1, finite; raises ``InvalidInputError`` naming ``name``."""
    a = np.asarray(path, dtype=float)
    if a.ndim != 2 or a.shape[1] != 7 or len(a) == 0 or not np.all(np.isfinite(a)):
        raise InvalidInputError(name, f"array of shape {a.shape}", "finite joint waypoints of shape (M, 7), M >= 1")
    return a
