"""The observe/execute protocol between planning and whatever runs the robot.

The planner never talks to a simulator directly. A backend offers

* ``observe() -> Observation``: RGB-D frames with intrinsics and camera poses, per-object segmentation
  ids, and the robot's own state (what a real robot sees), and
* ``execute(steps) -> Outcome``: a sequence of :data:`Step` s (joint paths, end-effector set-points,
  gripper commands) tracked by the backend's own controller; simulated backends also judge the goal.

``PyBulletBackend`` (``nodtamp.sim``) implements it for the built-in tasks; a MuJoCo/robosuite backend
(LIBERO) or a real-robot adapter implements the same two methods and needs no change in planning.

Frames and units: metres, radians, 4x4 homogeneous poses ``T_a_b`` (``p_a = T_a_b @ p_b``, see
``nodtamp.geometry``). "ee" is the tool centre point (TCP) of the parallel gripper, midway between the
fingertip pads; its z-axis is the approach direction and its y-axis the finger closing direction (the
convention of the semantic grasp frames in ``nodtamp.shapes``). Each backend documents where its TCP
sits on its hand (``nodtamp.sim.kinematics.T_HAND_TCP`` for the Panda).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from nodtamp.errors import InvalidInputError

__all__ = [
    "Backend",
    "CameraFrame",
    "EESetpoints",
    "GripperCommand",
    "JointPath",
    "Observation",
    "Outcome",
    "Step",
    "StepReport",
    "check_pose_array",
]


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _as_array(name: str, value: object, shape: tuple[int | None, ...], dtype: object) -> np.ndarray:
    """``value`` as a read-only array of ``dtype`` whose shape matches ``shape`` (None = any size)."""
    try:
        a = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(name, type(value).__name__, f"an array of shape {shape}") from exc
    if a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape, strict=True)):
        spec = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InvalidInputError(name, f"array of shape {a.shape}", f"shape {spec}")
    if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
        raise InvalidInputError(name, "an array containing NaN or inf", "finite values")
    return _readonly(a)


def check_pose_array(name: str, T: object) -> np.ndarray:
    """Validate (..., 4, 4) rigid transforms (orthonormal rotation, last row 0 0 0 1); return float64."""
    a = np.asarray(T, dtype=np.float64)
    if a.ndim < 2 or a.shape[-2:] != (4, 4):
        raise InvalidInputError(name, f"array of shape {a.shape}", "shape (..., 4, 4) homogeneous poses")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(name, "poses containing NaN or inf", "finite poses")
    R = a[..., :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max(initial=0.0)
    bottom = np.abs(a[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(initial=0.0)
    if err > 1e-4 or bottom > 1e-9 or np.any(np.linalg.det(R) < 0):
        raise InvalidInputError(name, f"non-rigid poses (|R R^T - I| = {err:.2g})", "rigid 4x4 transforms")
    return a


# ------------------------------------------------------------------------------------------------ observe


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One rendered (or captured) RGB-D image with segmentation.

    Camera convention (OpenCV / pinhole): the camera frame has x to the right of the image, y down the
    image and z forward along the optical axis. Pixel (row v, column u) has its centre at image
    coordinates (u, v) (integer pixel centres), so a point p_c = (x, y, z) in the camera frame projects
    to u = fx x / z + cx, v = fy y / z + cy with ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, and a
    pixel with metric depth d back-projects to ``p_world = R K^-1 (u d, v d, d) + t`` where
    ``T_world_camera = [[R, t], [0, 1]]``.

    Fields:
        rgb: (H, W, 3) uint8 colour image.
        depth: (H, W) float32 metric depth in metres along the optical axis (z of the camera frame, not
            the ray length); ``inf`` where nothing was hit (beyond the far plane).
        segmentation: (H, W) int32 segmentation ids (backend-specific ids; ``Observation.masks`` maps
            object names to them); -1 for background.
        K: (3, 3) float64 intrinsics.
        T_world_camera: (4, 4) float64 camera pose in the world (OpenCV axes as above).
        name: camera name (e.g. ``"front"``).
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        rgb = _as_array("CameraFrame.rgb", self.rgb, (None, None, 3), np.uint8)
        h, w = rgb.shape[:2]
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "depth", _as_array_depth(self.depth, (h, w)))
        object.__setattr__(
            self, "segmentation", _as_array("CameraFrame.segmentation", self.segmentation, (h, w), np.int32)
        )
        object.__setattr__(self, "K", _as_array("CameraFrame.K", self.K, (3, 3), np.float64))
        object.__setattr__(
            self,
            "T_world_camera",
            _readonly(check_pose_array("CameraFrame.T_world_camera", self.T_world_camera)),
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) image size in pixels."""
        return self.depth.shape  # type: ignore[return-value]


def _as_array_depth(depth: object, hw: tuple[int, int]) -> np.ndarray:
    a = np.asarray(depth, dtype=np.float32)
    if a.shape != hw:
        raise InvalidInputError("CameraFrame.depth", f"array of shape {a.shape}", f"shape {hw} like rgb")
    if np.any(np.isnan(a)) or np.any(a < 0):
        raise InvalidInputError("CameraFrame.depth", "NaN or negative depths", "depths >= 0 (metres) or inf")
    return _readonly(a)


@dataclass(frozen=True, eq=False)
class Observation:
    """What the robot perceives at one instant.

    Fields:
        frames: the camera frames, one per camera.
        masks: object name -> the segmentation id(s) of that object in every frame's ``segmentation``
            (a tuple, since an object may be rendered as several bodies or links).
        joint_positions: (7,) arm joint angles in radians.
        gripper_width: distance between the fingertip pads in metres.
        T_world_ee: (4, 4) TCP pose in the world (forward kinematics of ``joint_positions``).
        categories: object name -> object category (e.g. ``"mug"``), as a perception system's detector
            would report it; empty when unknown.
    """

    frames: tuple[CameraFrame, ...]
    masks: Mapping[str, tuple[int, ...]]
    joint_positions: np.ndarray
    gripper_width: float
    T_world_ee: np.ndarray
    categories: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        frames = tuple(self.frames)
        for i, f in enumerate(frames):
            if not isinstance(f, CameraFrame):
                raise InvalidInputError(f"Observation.frames[{i}]", type(f).__name__, "a CameraFrame")
        object.__setattr__(self, "frames", frames)
        masks = {str(k): tuple(int(i) for i in np.atleast_1d(v)) for k, v in dict(self.masks).items()}
        object.__setattr__(self, "masks", masks)
        object.__setattr__(
            self,
            "joint_positions",
            _as_array("Observation.joint_positions", self.joint_positions, (7,), float),
        )
        object.__setattr__(self, "gripper_width", float(self.gripper_width))
        object.__setattr__(
            self, "T_world_ee", _readonly(check_pose_array("Observation.T_world_ee", self.T_world_ee))
        )
        object.__setattr__(self, "categories", dict(self.categories))


# ------------------------------------------------------------------------------------------------ execute


@dataclass(frozen=True, eq=False)
class JointPath:
    """Joint-space waypoints (M, 7) in radians, tracked one waypoint per control step.

    The controller may subdivide consecutive waypoints that are further apart than its per-step limit,
    so a sparse path from a motion planner is executed at a bounded joint speed.
    """

    positions: np.ndarray

    def __post_init__(self) -> None:
        a = _as_array("JointPath.positions", self.positions, (None, 7), np.float64)
        if len(a) == 0:
            raise InvalidInputError("JointPath.positions", "an empty path", "at least one (7,) waypoint")
        object.__setattr__(self, "positions", a)

    def __len__(self) -> int:
        return len(self.positions)


@dataclass(frozen=True, eq=False)
class EESetpoints:
    """End-effector (TCP) pose set-points (M, 4, 4) in the world, one per control step.

    The controller solves IK for each set-point (seeded with the previous solution, so the arm moves
    continuously) and tracks the joint targets; set-points further apart than its per-step limit are
    subdivided (linear in position, slerp in rotation).
    """

    T_world_ee: np.ndarray

    def __post_init__(self) -> None:
        a = check_pose_array("EESetpoints.T_world_ee", self.T_world_ee)
        if a.ndim == 2:
            a = a[None]
        if a.ndim != 3 or len(a) == 0:
            raise InvalidInputError(
                "EESetpoints.T_world_ee", f"array of shape {a.shape}", "shape (M, 4, 4), M >= 1"
            )
        object.__setattr__(self, "T_world_ee", _readonly(a))

    def __len__(self) -> int:
        return len(self.T_world_ee)


@dataclass(frozen=True)
class GripperCommand:
    """Open or close the parallel gripper.

    Fields:
        close: True closes the fingers (grasp), False opens them fully.
        force_n: finger force limit in newtons per finger while closing (force control: the fingers
            squeeze the object with at most this force); opening uses the same limit.
        wait_s: seconds the controller keeps the arm still while the fingers move; 0 returns at once
            (the fingers keep moving during the following steps).
    """

    close: bool
    force_n: float = 40.0
    wait_s: float = 0.5

    def __post_init__(self) -> None:
        if not isinstance(self.close, (bool, np.bool_)):
            raise InvalidInputError("GripperCommand.close", repr(self.close), "True (close) or False (open)")
        if not (np.isfinite(self.force_n) and self.force_n > 0):
            raise InvalidInputError("GripperCommand.force_n", self.force_n, "a finite force > 0 (newtons)")
        if not (np.isfinite(self.wait_s) and self.wait_s >= 0):
            raise InvalidInputError("GripperCommand.wait_s", self.wait_s, "a duration >= 0 (seconds)")


Step = JointPath | EESetpoints | GripperCommand
"""One execution step: a joint path, a run of TCP set-points, or a gripper command."""


@dataclass(frozen=True, eq=False)
class StepReport:
    """How one step went.

    Fields:
        kind: ``"joint_path"``, ``"ee_setpoints"`` or ``"gripper"``.
        completed: False when the step was aborted (unreachable set-point, ...).
        position_errors_m: (K,) TCP position tracking error after each control step of this step (metres).
        rotation_errors_rad: (K,) TCP rotation tracking error after each control step (radians).
        message: why the step was aborted, or "".
    """

    kind: str
    completed: bool
    position_errors_m: np.ndarray
    rotation_errors_rad: np.ndarray
    message: str = ""

    @property
    def max_position_error_m(self) -> float:
        return float(self.position_errors_m.max(initial=0.0))


@dataclass(frozen=True, eq=False)
class Outcome:
    """Result of ``Backend.execute``.

    Fields:
        success: the goal holds (simulated backends judge it from ground truth after the robot let go and
            the scene settled); without a goal: every step completed.
        messages: human-readable log lines (aborted steps, goal checks, ...).
        steps: one ``StepReport`` per executed step, with per-control-step tracking errors.
        info: final ground-truth information for reporting only (object poses, predicate details);
            planning must not read it.
    """

    success: bool
    messages: tuple[str, ...] = ()
    steps: tuple[StepReport, ...] = ()
    info: Mapping[str, Any] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        """True when every step ran to its end."""
        return all(s.completed for s in self.steps)


@runtime_checkable
class Backend(Protocol):
    """A world the planner can perceive and act in (simulator or real robot)."""

    def observe(self) -> Observation:
        """Current RGB-D frames, object masks and robot state."""
        ...

    def execute(self, steps: Sequence[Step]) -> Outcome:
        """Track ``steps`` in order with the backend's controller; report how it went."""
        ...
