"""The ToolHang frame: an L-shaped hanger; its peg goes into the stand's hole, its hook arm carries the tool."""

from __future__ import annotations

import dataclasses

import manifold3d
import numpy as np

from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.primitives import CIRCULAR_SEGMENTS, m_frustum
from nodtamp.shapes.validation import check_positive, require

# The arm's top stays this far below the peg's top: a cylinder tangent to the peg's top face would hand
# the boolean kernel a degenerate (tangent) contact.
ARM_DROP = 0.001
# The tip is thinner than the arm so its base disk lies strictly inside the arm (no tangent contact).
TIP_RADIUS_FRAC = 0.8
FRAME_GRASP_HEIGHT_FRAC = 0.6
HOOK_POINT_FRAC = 0.7


def _cylinder(p0: np.ndarray, p1: np.ndarray, radius: float, n: int = 16) -> np.ndarray:
    """Points of a circumscribed n-gon prism around the segment p0-p1 (its hull contains the cylinder)."""
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)  # circumscribed: the prism contains the cylinder
    ring = (radius / np.cos(np.pi / n)) * (np.cos(a)[:, None] * u + np.sin(a)[:, None] * v)
    return np.concatenate([p0 + ring, p1 + ring])


@dataclasses.dataclass(frozen=True)
class HangFrame(ShapeInstance):
    """L-shaped hanger: vertical peg, horizontal hook arm along +x at the top, small upward tip at its end.

    Object frame: the peg's bottom end at the origin, peg along +z (radius ``peg_radius``, length
    ``peg_length``). Arm: cylinder of radius ``arm_radius`` along +x from x = 0 to ``arm_length``, its axis
    at z = ``arm_z``. Tip: vertical cylinder of radius 0.8 * ``arm_radius`` centred at x = arm_length -
    arm_radius, rising ``tip_height`` above the arm axis. Lengths in metres.
    """

    category = "frame"

    peg_radius: float
    peg_length: float
    arm_radius: float
    arm_length: float
    tip_height: float

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        require(
            self.arm_radius < self.peg_radius,
            f"{cls}.arm_radius",
            self.arm_radius,
            f"< peg_radius = {self.peg_radius} (arm end buried in the peg)",
        )
        require(
            self.arm_length > self.peg_radius + 2 * self.arm_radius,
            f"{cls}.arm_length",
            self.arm_length,
            f"> peg_radius + 2 * arm_radius = {self.peg_radius + 2 * self.arm_radius}",
        )
        require(
            self.tip_height > self.arm_radius,
            f"{cls}.tip_height",
            self.tip_height,
            f"> arm_radius = {self.arm_radius} (tip must rise above the arm)",
        )
        require(
            self.peg_length > 2 * self.arm_radius + ARM_DROP,
            f"{cls}.peg_length",
            self.peg_length,
            f"> 2 * arm_radius + {ARM_DROP}",
        )

    @property
    def arm_z(self) -> float:
        """Height of the hook arm's axis (metres)."""
        return self.peg_length - self.arm_radius - ARM_DROP

    @property
    def tip_x(self) -> float:
        """x of the tip's axis (metres)."""
        return self.arm_length - self.arm_radius

    def _solid(self) -> manifold3d.Manifold:
        ra = self.arm_radius
        peg = m_frustum(0.0, self.peg_length, self.peg_radius, self.peg_radius)
        arm = (
            manifold3d.Manifold.cylinder(self.arm_length, ra, ra, CIRCULAR_SEGMENTS)
            .rotate((0.0, 90.0, 0.0))  # +z axis -> +x axis
            .translate((0.0, 0.0, self.arm_z))
        )
        r_tip = TIP_RADIUS_FRAC * ra
        tip = m_frustum(self.arm_z, self.arm_z + self.tip_height, r_tip, r_tip).translate(
            (self.tip_x, 0.0, 0.0)
        )
        return peg + arm + tip

    def _inside(self, p: np.ndarray) -> np.ndarray:
        x, y, z = p[:, 0], p[:, 1], p[:, 2]
        peg = (x * x + y * y <= self.peg_radius**2) & (z >= 0.0) & (z <= self.peg_length)
        dz = z - self.arm_z
        arm = (y * y + dz * dz <= self.arm_radius**2) & (x >= 0.0) & (x <= self.arm_length)
        dx = x - self.tip_x
        tip = (
            (dx * dx + y * y <= (TIP_RADIUS_FRAC * self.arm_radius) ** 2)
            & (dz >= 0.0)
            & (dz <= self.tip_height)
        )
        return peg | arm | tip

    def _convex_parts(self) -> list[np.ndarray]:
        """Peg, hook arm and tip as three circumscribed prisms: VHACD's hulls bulged ~1 mm, a large
        share of the 2-3 mm the tool's ring has around the hook's tip."""
        z = self.arm_z
        return [
            _cylinder(np.zeros(3), np.array([0.0, 0.0, self.peg_length]), self.peg_radius),
            _cylinder(np.array([0.0, 0.0, z]), np.array([self.arm_length, 0.0, z]), self.arm_radius),
            _cylinder(
                np.array([self.tip_x, 0.0, z]),
                np.array([self.tip_x, 0.0, z + self.tip_height]),
                TIP_RADIUS_FRAC * self.arm_radius,
            ),
        ]

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``peg_tip``: the peg's bottom end (origin); z-axis = -z (insertion direction), x = +x, y = -y.
        * ``grasp``: side grasp of the peg at 60 % of its length; approach z-axis = +y (from the -y side,
          clear of the arm), closing y-axis = +x (across the peg), x-axis = +z (finger pads along the peg).
        * ``hook``: point on the arm's axis 70 % along it, identity rotation (the arm runs along its x).
        """
        return {
            "peg_tip": grasp_pose((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, -1.0, 0.0)),
            "grasp": grasp_pose(
                (0.0, 0.0, FRAME_GRASP_HEIGHT_FRAC * self.peg_length), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)
            ),
            "hook": pose((HOOK_POINT_FRAC * self.arm_length, 0.0, self.arm_z)),
        }
