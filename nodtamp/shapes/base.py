"""The object base class of the procedural families: ``ShapeInstance`` (and the box-minus-box ``BoxShell``).

Every object is a frozen dataclass of its parameters (metres) plus a ``name``. It owns

* ``mesh()``: a watertight triangle mesh built from manifold3d booleans of primitives,
* ``occupancy(points)``: the exact analytic inside test of the same primitives,
* ``frames()``: named semantic frames ``T_obj_frame`` (4x4, object frame <- named frame),
* ``export_obj`` / ``collision_obj``: the visual OBJ and a cached VHACD convex decomposition.

Object frame convention: z up, the object rests on the plane z = 0 (its lowest point is at z = 0), and
axisymmetric bodies are centred on x = y = 0.

Grasp frames follow the Franka Panda hand (see :mod:`nodtamp.shapes.frames`). The solids and their inside
tests are in :mod:`nodtamp.shapes.primitives`, the files in :mod:`nodtamp.shapes.mesh_io`, the splits in
:mod:`nodtamp.shapes.family`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, ClassVar

import manifold3d
import numpy as np
import trimesh

from nodtamp.errors import UnknownNameError
from nodtamp.shapes.mesh_io import VHACD_PARAMS, default_cache_dir, run_vhacd, write_hulls, write_obj
from nodtamp.shapes.primitives import in_box, m_box, manifold_to_trimesh
from nodtamp.shapes.validation import check_positive, validate_points

# Bump when a builder changes geometry for the same parameters, so stale cached OBJ files are not reused.
GEOMETRY_VERSION = 1
# Bump when the convex decompositions change for the same parameters.
COLLISION_VERSION = 1


def _digest(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


@dataclasses.dataclass(frozen=True)
class ShapeInstance(ABC):
    """One object: frozen parameters (metres) + ``name``; equality and hashing ignore the name.

    Subclasses set ``category`` and implement ``_solid`` (manifold3d), ``_inside`` (analytic occupancy on
    validated points) and ``frames``.
    """

    category: ClassVar[str] = ""

    # kw_only keeps ``name`` after the subclass parameters in __init__; compare=False makes two objects
    # with the same geometry equal (and share cached files) whatever they are called.
    name: str = dataclasses.field(default="", compare=False, kw_only=True)

    def __post_init__(self) -> None:
        self._validate()
        if not self.name:
            # object.__setattr__ because the dataclass is frozen; the default name is stable across runs.
            object.__setattr__(self, "name", f"{self.category}_{self.param_hash()[:8]}")

    # --- to implement -------------------------------------------------------------------------------------

    def _validate(self) -> None:
        """Raise InvalidInputError for inconsistent parameters (override; default: all params > 0)."""
        check_positive(self, *self.params())

    @abstractmethod
    def _solid(self) -> manifold3d.Manifold:
        """The object as a manifold3d solid in the object frame."""

    @abstractmethod
    def _inside(self, p: np.ndarray) -> np.ndarray:
        """Analytic inside test of validated (N, 3) object-frame points -> (N,) bool."""

    @abstractmethod
    def frames(self) -> dict[str, np.ndarray]:
        """Named semantic frames ``T_obj_frame`` (4x4 float64, object frame <- named frame)."""

    # --- parameters and identity --------------------------------------------------------------------------

    def params(self) -> dict[str, float]:
        """Geometric parameters (metres or dimensionless), without the name."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "name"}

    def param_hash(self) -> str:
        """12 hex digits identifying category, geometry version and parameters (stable across runs)."""
        payload = {k: repr(float(v)) for k, v in self.params().items()}
        return _digest({"category": self.category, "version": GEOMETRY_VERSION, "params": payload})

    def frame(self, frame_name: str) -> np.ndarray:
        """One named frame ``T_obj_frame``; raises UnknownNameError listing the valid frame names."""
        frames = self.frames()
        if frame_name not in frames:
            raise UnknownNameError("frame", frame_name, frames)
        return frames[frame_name]

    # --- geometry -----------------------------------------------------------------------------------------

    @functools.cached_property
    def _mesh_cache(self) -> trimesh.Trimesh:
        # cached_property writes to the instance __dict__ directly, which a frozen dataclass allows.
        return manifold_to_trimesh(self._solid(), f"{self.category} {self.name!r}")

    def mesh(self) -> trimesh.Trimesh:
        """Watertight visual/collision-accurate mesh in the object frame (metres).

        Built once per instance; a copy is returned so callers may transform it freely.
        """
        return self._mesh_cache.copy()

    def occupancy(self, points: np.ndarray) -> np.ndarray:
        """Exact analytic inside test: (N, 3) object-frame points (metres) -> (N,) bool."""
        return np.asarray(self._inside(validate_points(points)), dtype=bool)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) axis-aligned bounds [min, max] of the mesh (metres)."""
        return self._mesh_cache.bounds.copy()

    def __getstate__(self) -> dict[str, Any]:
        # Do not pickle the cached mesh (large and cheap to rebuild), e.g. when sent to worker processes.
        state = dict(self.__dict__)
        state.pop("_mesh_cache", None)
        return state

    # --- files --------------------------------------------------------------------------------------------

    def export_obj(self, directory: str | os.PathLike[str]) -> Path:
        """Write the visual mesh to ``<directory>/<name>-<hash>.obj`` (reused if present); return the path."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"{self.name}-{self.param_hash()}.obj"
        if not path.exists():
            write_obj(self._mesh_cache, path)
        return path

    def _convex_parts(self) -> list[np.ndarray] | None:
        """Exact convex decomposition as a list of (M, 3) point sets (each part = their convex hull), or
        None to let VHACD decompose the mesh. Override where VHACD is wrong (it fills blind holes) or slow."""
        return None

    def collision_hash(self) -> str:
        """Hash of the parameters and the decomposition settings; keys the cached convex decomposition."""
        settings: Any = "exact" if self._convex_parts() is not None else VHACD_PARAMS
        return _digest({"shape": self.param_hash(), "collision": settings, "version": COLLISION_VERSION})

    def collision_obj(self, cache_dir: str | os.PathLike[str] | None = None) -> Path:
        """Path of an OBJ convex decomposition of this object, one ``o`` block per convex hull.

        Objects with an exact decomposition (``_convex_parts``: bin, cabinet, stand, bowl, frame, tool)
        write their hulls directly; mugs run ``pybullet.vhacd`` on the visual mesh. Cached as
        ``<cache_dir>/<category>-<collision_hash>-collision.obj`` and reused when the file exists;
        ``cache_dir`` defaults to ``default_cache_dir()``.
        """
        cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        cache_dir.mkdir(parents=True, exist_ok=True)
        out_path = cache_dir / f"{self.category}-{self.collision_hash()}-collision.obj"
        if out_path.exists():
            return out_path
        parts = self._convex_parts()
        if parts is not None:
            write_hulls(parts, out_path)
        else:
            self._run_vhacd(cache_dir, out_path)
        return out_path

    def _run_vhacd(self, cache_dir: Path, out_path: Path) -> None:
        in_path = self.export_obj(cache_dir)
        run_vhacd(in_path, out_path, f"{self.category} {self.name!r}")


class BoxShell(ShapeInstance):
    """An outer box minus a box cavity (bins, cabinets): subclasses give the two boxes."""

    @abstractmethod
    def _outer(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]: ...

    @abstractmethod
    def _cavity(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]: ...

    def _solid(self) -> manifold3d.Manifold:
        return m_box(*self._outer()) - m_box(*self._cavity())

    def _inside(self, p: np.ndarray) -> np.ndarray:
        # Closed outer box minus the cavity including its boundary: faces between them stay solid.
        return in_box(p, *self._outer()) & ~in_box(p, *self._cavity())
