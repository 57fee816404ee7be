"""Shared machinery of the procedural object families.

Every object is a frozen dataclass of its parameters (metres) plus a ``name``. It owns

* ``mesh()``: a watertight triangle mesh built from manifold3d booleans of primitives,
* ``occupancy(points)``: the exact analytic inside test of the same primitives,
* ``frames()``: named semantic frames ``T_obj_frame`` (4x4, object frame <- named frame),
* ``export_obj`` / ``collision_obj``: the visual OBJ and a cached VHACD convex decomposition.

Object frame convention: z up, the object rests on the plane z = 0 (its lowest point is at z = 0), and
axisymmetric bodies are centred on x = y = 0.

Grasp frames follow the Franka Panda hand: the frame origin is the tool centre point (TCP, midway between
the fingertips), its z-axis is the approach direction (palm -> fingers, into the object) and its y-axis is
the finger closing direction.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import sys
import uuid
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import manifold3d
import numpy as np
import trimesh

from nodtamp.errors import InvalidInputError, UnknownNameError

# Bump when a builder changes geometry for the same parameters, so stale cached OBJ files are not reused.
GEOMETRY_VERSION = 1

# 96 segments keep the chord error of a 5 cm radius circle at 0.027 mm, far below the 0.5 mm budget
# between the faceted mesh and the analytic occupancy.
CIRCULAR_SEGMENTS = 96
# Tube cross-sections (torus bars) are small (<= 7 mm radius): 48 segments give < 0.02 mm chord error.
TUBE_SEGMENTS = 48
# Geodesic spheres: the chord error of a 10 cm sphere with 128 segments is ~0.03 mm.
SPHERE_SEGMENTS = 128

# Cutting primitives (cavities, holes) overshoot the faces they open by this much, so that no coplanar
# faces reach the boolean kernel.
CUT_EPS = 0.002

# VHACD settings: ~0.5-1.5 s per mug / frame / tool at 100k voxels, which resolves 3 mm walls.
VHACD_PARAMS: dict[str, float | int] = {
    "resolution": 100_000,
    "concavity": 0.001,
    "maxNumVerticesPerCH": 64,
    "minVolumePerCH": 0.0001,
}


# Bump when the convex decompositions change for the same parameters.
COLLISION_VERSION = 1


def default_cache_dir() -> Path:
    """Default directory of cached meshes: ``~/.cache/nodtamp/meshes``."""
    return Path.home() / ".cache" / "nodtamp" / "meshes"


# ----------------------------------------------------------------------------------------------------------
# Input validation and small geometry helpers
# ----------------------------------------------------------------------------------------------------------


def validate_points(points: object, name: str = "points") -> np.ndarray:
    """Return ``points`` as a float64 (N, 3) array; raise InvalidInputError if it is not (N, 3) finite."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(
            name, type(points).__name__, "an (N, 3) array of finite floats (metres)"
        ) from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidInputError(
            name, f"array of shape {arr.shape}", "an (N, 3) array of finite floats (metres)"
        )
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            name,
            f"{int(bad.sum())} rows with NaN/inf (first at row {int(np.argmax(bad))})",
            "finite coordinates",
        )
    return arr


def check_positive(instance: object, *field_names: str) -> None:
    """Raise InvalidInputError unless every named attribute of ``instance`` is a finite number > 0."""
    for field_name in field_names:
        value = getattr(instance, field_name)
        if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value) and value > 0):
            raise InvalidInputError(
                f"{type(instance).__name__}.{field_name}", value, "a finite number > 0 (metres)"
            )


def require(condition: bool, name: str, got: object, expected: str) -> None:
    """Raise InvalidInputError(name, got, expected) unless ``condition`` holds."""
    if not condition:
        raise InvalidInputError(name, got, expected)


def pose(position: np.ndarray | tuple[float, float, float], rotation: np.ndarray | None = None) -> np.ndarray:
    """4x4 homogeneous transform from a (3,) position (metres) and an optional (3, 3) rotation."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    T[:3, 3] = position
    return T


def grasp_pose(
    position: np.ndarray | tuple[float, float, float],
    approach: np.ndarray | tuple[float, float, float],
    closing: np.ndarray | tuple[float, float, float],
) -> np.ndarray:
    """Panda-convention TCP pose ``T_obj_tcp``: z-axis = approach, y-axis = closing, x = y cross z.

    ``closing`` is orthogonalised against ``approach`` so the rotation is always proper (det +1).
    """
    z = np.asarray(approach, dtype=np.float64)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, dtype=np.float64)
    y = y - z * (y @ z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return pose(position, np.column_stack([x, y, z]))


# ----------------------------------------------------------------------------------------------------------
# manifold3d primitives; each one matches an analytic inside test used by ``occupancy``
# ----------------------------------------------------------------------------------------------------------


def m_frustum(
    z0: float, z1: float, r0: float, r1: float, segments: int = CIRCULAR_SEGMENTS
) -> manifold3d.Manifold:
    """Solid frustum about the z-axis from z0 (radius r0) to z1 (radius r1)."""
    return manifold3d.Manifold.cylinder(z1 - z0, r0, r1, segments).translate((0.0, 0.0, z0))


def m_box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> manifold3d.Manifold:
    """Axis-aligned solid box with corners ``lo`` and ``hi`` (metres)."""
    size = tuple(float(h - l) for l, h in zip(lo, hi, strict=True))
    return manifold3d.Manifold.cube(size).translate(tuple(float(v) for v in lo))


def m_torus_z(major: float, minor: float) -> manifold3d.Manifold:
    """Torus centred at the origin with its ring in the x-y plane (ring axis = z)."""
    ring = manifold3d.CrossSection.circle(minor, TUBE_SEGMENTS).translate((major, 0.0))
    return ring.revolve(CIRCULAR_SEGMENTS)


def in_torus_z(dx: np.ndarray, dy: np.ndarray, dz: np.ndarray, major: float, minor: float) -> np.ndarray:
    """Inside test of ``m_torus_z`` for offsets (dx, dy, dz) from the torus centre."""
    q = np.sqrt(dx * dx + dy * dy) - major
    return q * q + dz * dz <= minor * minor


def in_box(p: np.ndarray, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """Inside test of the axis-aligned box [lo, hi] for (N, 3) points -> (N,) bool."""
    return np.all((p >= np.asarray(lo)) & (p <= np.asarray(hi)), axis=1)


def manifold_to_trimesh(solid: manifold3d.Manifold, label: str) -> trimesh.Trimesh:
    """Convert a manifold3d solid to a trimesh and check it is a watertight, positive volume."""
    mesh64 = solid.to_mesh64()
    vertices = np.asarray(mesh64.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh64.tri_verts, dtype=np.int64)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    if not (mesh.is_watertight and mesh.is_volume):
        # A builder bug, not a user error: the parameters passed validation.
        raise RuntimeError(f"mesh of {label} is not a watertight volume (manifold status {solid.status()})")
    return mesh


@contextlib.contextmanager
def _stdout_silenced() -> Iterator[None]:
    """Silence C-level stdout (VHACD prints its progress with printf)."""
    sys.stdout.flush()
    try:
        fd: int | None = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # stdout replaced by an object without a descriptor
        fd = None
    if fd is None:
        yield
        return
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)


def _write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write a plain OBJ (vertices and 1-based triangle indices only) atomically."""
    lines = [f"# nodtamp procedural mesh, {len(mesh.vertices)} vertices, {len(mesh.faces)} faces"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    # os.replace is atomic, so a concurrent reader never sees a half-written file.
    os.replace(tmp, path)


def _digest(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:12]


# ----------------------------------------------------------------------------------------------------------
# Base classes
# ----------------------------------------------------------------------------------------------------------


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
            _write_obj(self._mesh_cache, path)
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
            _write_hulls(parts, out_path)
        else:
            self._run_vhacd(cache_dir, out_path)
        return out_path

    def _run_vhacd(self, cache_dir: Path, out_path: Path) -> None:
        in_path = self.export_obj(cache_dir)
        token = uuid.uuid4().hex
        # VHACD writes to a private temporary name first, so concurrent callers never read partial files.
        tmp_out = cache_dir / f".{out_path.stem}.{token}.obj"
        log_path = cache_dir / f".{out_path.stem}.{token}.log"
        try:
            with _stdout_silenced():
                # Imported lazily and silenced: pybullet prints a banner, and only VHACD meshes need it.
                import pybullet

                pybullet.vhacd(str(in_path), str(tmp_out), str(log_path), **VHACD_PARAMS)
            if not tmp_out.exists() or tmp_out.stat().st_size == 0:
                raise RuntimeError(f"VHACD wrote no convex hulls for {self.category} {self.name!r}")
            os.replace(tmp_out, out_path)
        finally:
            tmp_out.unlink(missing_ok=True)
            log_path.unlink(missing_ok=True)


def _write_hulls(parts: list[np.ndarray], path: Path) -> None:
    """Write the convex hull of each point set as one ``o`` block of an OBJ file, atomically."""
    lines = [f"# nodtamp exact convex decomposition, {len(parts)} hulls"]
    offset = 1
    for i, points in enumerate(parts):
        hull = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
        lines.append(f"o convex_{i}")
        lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in hull.vertices]
        lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.faces]
        offset += len(hull.vertices)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)


def load_convex_hulls(path: str | os.PathLike[str]) -> list[trimesh.Trimesh]:
    """Read the hulls of a ``collision_obj`` file (one per ``o`` block) as convex trimeshes."""
    blocks: list[list[list[float]]] = []
    for line in Path(path).read_text().splitlines():
        if line.startswith("o ") or (line.startswith("v ") and not blocks):
            blocks.append([])
        if line.startswith("v "):
            blocks[-1].append([float(v) for v in line.split()[1:4]])
    # Faces are rebuilt from the points: every block is convex, so its hull is the block itself.
    return [trimesh.convex.convex_hull(np.asarray(b)) for b in blocks if len(b) >= 4]


def box_corners(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box [lo, hi]."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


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


class Family(ABC):
    """A procedural family of one category: random samples plus fixed train / held-out test splits.

    Splits are deterministic (fixed seeds); ``train_instances()[0]`` is the demo instance.
    """

    category: ClassVar[str] = ""
    n_train: ClassVar[int] = 24
    n_test: ClassVar[int] = 9
    train_seed: ClassVar[int] = 0
    test_seed: ClassVar[int] = 1

    @abstractmethod
    def sample(self, rng: np.random.Generator, name: str | None = None) -> ShapeInstance:
        """A random instance drawn with ``rng``."""

    @abstractmethod
    def demo_instance(self) -> ShapeInstance:
        """The fixed, mid-sized instance used for demonstrations."""

    def train_instances(self) -> list[ShapeInstance]:
        """``n_train`` fixed instances; element 0 is the demo instance."""
        return list(self._train)

    def test_instances(self) -> list[ShapeInstance]:
        """``n_test`` fixed held-out instances, each different from every training instance."""
        return list(self._test)

    # --- split construction (override ``_is_held_out`` or the builders for stricter rules) ---------------

    @functools.cached_property
    def _train(self) -> tuple[ShapeInstance, ...]:
        return tuple(self._build_train())

    @functools.cached_property
    def _test(self) -> tuple[ShapeInstance, ...]:
        return tuple(self._build_test())

    def _build_train(self) -> list[ShapeInstance]:
        rng = np.random.default_rng(self.train_seed)
        demo = self.demo_instance()
        return [demo] + [
            self.sample(rng, name=f"{self.category}_train_{i:02d}") for i in range(1, self.n_train)
        ]

    def _build_test(self) -> list[ShapeInstance]:
        rng = np.random.default_rng(self.test_seed)
        train = self.train_instances()
        test: list[ShapeInstance] = []
        for _ in range(1000 * self.n_test):
            if len(test) == self.n_test:
                break
            candidate = self.sample(rng, name=f"{self.category}_test_{len(test):02d}")
            if self._is_held_out(candidate, train):
                test.append(candidate)
        if len(test) != self.n_test:  # only reachable if the sampling ranges are edited inconsistently
            raise RuntimeError(f"could not draw {self.n_test} held-out {self.category} instances")
        return test

    def _is_held_out(self, candidate: ShapeInstance, train: list[ShapeInstance]) -> bool:
        """Default rule: some parameter differs by >= 5 % from each training instance."""
        return all(relative_difference(candidate, other) >= 0.05 for other in train)


def relative_difference(a: ShapeInstance, b: ShapeInstance, keys: tuple[str, ...] | None = None) -> float:
    """Largest relative difference |a - b| / max(|a|, |b|) over the parameters ``keys`` (default: all)."""
    pa, pb = a.params(), b.params()
    keys = tuple(pa) if keys is None else keys
    return max(abs(pa[k] - pb[k]) / max(abs(pa[k]), abs(pb[k]), 1e-12) for k in keys)
