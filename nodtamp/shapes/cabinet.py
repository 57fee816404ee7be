"""Cabinets: a closed box with one side opening facing -x, sized so that one given mug fits inside."""

from __future__ import annotations

import dataclasses

import numpy as np

from nodtamp.errors import InvalidInputError
from nodtamp.shapes.base import BoxShell, ShapeInstance
from nodtamp.shapes.family import Family
from nodtamp.shapes.frames import grasp_pose, pose
from nodtamp.shapes.mug import Mug, MugFamily, sample_mug
from nodtamp.shapes.primitives import CUT_EPS, box_corners

# A top-down hand needs more than this above the mug, so a cabinet at most this much taller than its mug
# forces a side (horizontal) insertion.
MAX_TOP_CLEARANCE = 0.015
DEFAULT_WALL = 0.012
# Horizontal clearance on every side of the mug's bounding cylinder.
SIDE_CLEARANCE = 0.015
# Interior depth (along x) over interior width. A square footprint leaves the cloud's two horizontal
# principal axes nearly tied (eigenvalue ratio 0.74-0.91 on perceived clouds), so the NDF's principal
# frame turned with the camera view: its first axis lay 75-122 deg from the cabinet's x axis across
# MugInsertion / TableClearHard layouts, and the insertion inherited a 25-50 deg heading error.
# A deeper box makes depth the clear first axis.
DEPTH_RATIO = 1.5


@dataclasses.dataclass(frozen=True)
class Cabinet(BoxShell):
    """A box open on its -x face, in its object frame: z up, base on z = 0, outer box centred on x = y = 0.

    Interior: ``interior_depth`` along x, ``interior_width`` along y, ``interior_height`` along z. Floor,
    top, back (+x) and side walls are ``wall`` thick; the -x face is open. Lengths in metres.
    """

    category = "cabinet"

    interior_depth: float
    interior_width: float
    interior_height: float
    wall: float = DEFAULT_WALL

    @classmethod
    def for_mug(
        cls,
        mug: Mug,
        clearance: float = MAX_TOP_CLEARANCE,
        name: str | None = None,
        wall: float = DEFAULT_WALL,
    ) -> Cabinet:
        """Cabinet whose interior holds ``mug`` at any yaw about its axis, with ``clearance`` above it.

        Interior height = mug height + ``clearance`` (0 < clearance <= 0.015 m, so a top-down hand cannot
        enter); interior width = diameter of the mug's bounding cylinder (2 * ``mug.max_radius``,
        body + handle) + 2 * 0.015 m; interior depth = ``DEPTH_RATIO`` (1.5) * width.
        """
        if not isinstance(mug, Mug):
            raise InvalidInputError("mug", type(mug).__name__, "a nodtamp.shapes.Mug")
        if not (0.0 < clearance <= MAX_TOP_CLEARANCE):
            raise InvalidInputError("clearance", clearance, f"in (0, {MAX_TOP_CLEARANCE}] metres")
        side = 2 * mug.max_radius + 2 * SIDE_CLEARANCE
        return cls(
            interior_depth=DEPTH_RATIO * side,
            interior_width=side,
            interior_height=mug.height + clearance,
            wall=wall,
            name=name or f"cabinet_for_{mug.name}",
        )

    @property
    def outer_size(self) -> np.ndarray:
        """(3,) outer size (x, y, z) in metres: back wall only along x, two walls along y and z."""
        t = self.wall
        return np.array([self.interior_depth + t, self.interior_width + 2 * t, self.interior_height + 2 * t])

    def _outer(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        sx, sy, sz = (float(v) for v in self.outer_size)
        return (-sx / 2, -sy / 2, 0.0), (sx / 2, sy / 2, sz)

    def _cavity(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        t = self.wall
        x_open = -float(self.outer_size[0]) / 2
        half_w = self.interior_width / 2
        # Overshoot the open -x face so the boolean never sees coplanar faces there.
        return (x_open - CUT_EPS, -half_w, t), (
            x_open + self.interior_depth,
            half_w,
            t + self.interior_height,
        )

    def _convex_parts(self) -> list[np.ndarray]:
        # Floor, top, back and two side walls: exact boxes.
        (x0, y0, _), (x1, y1, z1) = self._outer()
        t = self.wall
        boxes = [
            ((x0, y0, 0.0), (x1, y1, t)),
            ((x0, y0, z1 - t), (x1, y1, z1)),
            ((x1 - t, y0, 0.0), (x1, y1, z1)),
            ((x0, y0, 0.0), (x1, y0 + t, z1)),
            ((x0, y1 - t, 0.0), (x1, y1, z1)),
        ]
        return [box_corners(lo, hi) for lo, hi in boxes]

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame``:

        * ``interior``: centre of the inner floor, identity rotation (place a mug's ``bottom`` here).
        * ``opening``: centre of the open -x face; z-axis = +x (pointing into the cabinet), y-axis = +y,
          x-axis = -z.
        * ``bottom``: identity at the origin.
        """
        x_open = -float(self.outer_size[0]) / 2
        t = self.wall
        return {
            "interior": pose((x_open + self.interior_depth / 2, 0.0, t)),
            "opening": grasp_pose(
                (x_open, 0.0, t + self.interior_height / 2), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
            ),
            "bottom": pose((0.0, 0.0, 0.0)),
        }


class CabinetFamily(Family):
    """Cabinets made ``for_mug`` each mug of ``MugFamily``: train / test cabinets index-match the train /
    test mugs (``train_instances()[i]`` holds ``MugFamily().train_instances()[i]``)."""

    category = "cabinet"

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Cabinet:
        return Cabinet.for_mug(sample_mug(rng, None), name=name)

    def demo_instance(self) -> Cabinet:
        return Cabinet.for_mug(MugFamily().demo_instance(), name="cabinet_demo")

    def _build_train(self) -> list[ShapeInstance]:
        mugs = MugFamily().train_instances()
        rest = [Cabinet.for_mug(m, name=f"cabinet_train_{i:02d}") for i, m in enumerate(mugs) if i > 0]
        return [self.demo_instance(), *rest]

    def _build_test(self) -> list[ShapeInstance]:
        return [
            Cabinet.for_mug(m, name=f"cabinet_test_{i:02d}")
            for i, m in enumerate(MugFamily().test_instances())
        ]
