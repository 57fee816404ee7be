"""Bins: open-topped boxes."""

from __future__ import annotations

import dataclasses

import numpy as np

from nodtamp.shapes.base import BoxShell
from nodtamp.shapes.family import Family
from nodtamp.shapes.frames import pose
from nodtamp.shapes.primitives import CUT_EPS, box_corners
from nodtamp.shapes.validation import check_positive, require


@dataclasses.dataclass(frozen=True)
class Bin(BoxShell):
    """An open box in its object frame: z up, base on z = 0, centred on x = y = 0.

    Outer size ``size_x`` x ``size_y`` x ``size_z``; side walls ``wall`` thick, floor ``floor`` thick, open
    at the top. Lengths in metres.
    """

    category = "bin"

    size_x: float
    size_y: float
    size_z: float
    wall: float
    floor: float

    def _validate(self) -> None:
        check_positive(self, *self.params())
        cls = type(self).__name__
        smallest = min(self.size_x, self.size_y)
        require(
            2 * self.wall < smallest, f"{cls}.wall", self.wall, f"< min(size_x, size_y) / 2 = {smallest / 2}"
        )
        require(self.floor < self.size_z, f"{cls}.floor", self.floor, f"< size_z = {self.size_z}")

    def _outer(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        hx, hy = self.size_x / 2, self.size_y / 2
        return (-hx, -hy, 0.0), (hx, hy, self.size_z)

    def _cavity(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        ix, iy = self.size_x / 2 - self.wall, self.size_y / 2 - self.wall
        return (-ix, -iy, self.floor), (ix, iy, self.size_z + CUT_EPS)

    def _convex_parts(self) -> list[np.ndarray]:
        # Floor plus four walls: exact, where VHACD leaves phantom hulls in the interior.
        (x0, y0, _), (x1, y1, z1) = self._outer()
        (ix0, iy0, _), (ix1, iy1, _) = self._cavity()
        boxes = [
            ((x0, y0, 0.0), (x1, y1, self.floor)),
            ((x0, y0, 0.0), (ix0, y1, z1)),
            ((ix1, y0, 0.0), (x1, y1, z1)),
            ((ix0, y0, 0.0), (ix1, iy0, z1)),
            ((ix0, iy1, 0.0), (ix1, y1, z1)),
        ]
        return [box_corners(lo, hi) for lo, hi in boxes]

    def frames(self) -> dict[str, np.ndarray]:
        """Frames ``T_obj_frame`` (identity rotations): ``bottom`` (origin), ``interior`` (centre of the
        inner floor, the placing target) and ``rim`` (centre of the opening, z = size_z)."""
        return {
            "bottom": pose((0.0, 0.0, 0.0)),
            "interior": pose((0.0, 0.0, self.floor)),
            "rim": pose((0.0, 0.0, self.size_z)),
        }


class BinFamily(Family):
    """Bins: outer 0.18-0.26 x 0.14-0.2 x 0.07-0.1 m, walls and floor 6-8 mm."""

    category = "bin"
    train_seed = 1003
    test_seed = 2003

    def sample(self, rng: np.random.Generator, name: str | None = None) -> Bin:
        return Bin(
            size_x=rng.uniform(0.18, 0.26),
            size_y=rng.uniform(0.14, 0.2),
            size_z=rng.uniform(0.07, 0.1),
            wall=rng.uniform(0.006, 0.008),
            floor=rng.uniform(0.006, 0.008),
            name=name or "",
        )

    def demo_instance(self) -> Bin:
        return Bin(size_x=0.22, size_y=0.17, size_z=0.085, wall=0.007, floor=0.007, name="bin_demo")
