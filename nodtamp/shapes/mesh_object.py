"""Objects from mesh files: ``MeshObject``, an OBJ or STL file as a ``ShapeInstance`` of any category.

The file is read once, hashed (sha256 of its bytes) and parsed with trimesh (vertices merged, so an STL's
triangle soup closes up again). Its units times ``scale`` are metres and its +z is up (no axis change is
made; export z-up). The object frame follows the procedural shapes' convention (:mod:`nodtamp.shapes.base`):
the origin at the centre of the mesh's x-y bounding box, its lowest point at z = 0.

The mesh need not be watertight. ``occupancy`` is trimesh's exact ``contains`` for a watertight volume and
the generalized winding number (Jacobson et al. 2013, inside where it exceeds 1/2) otherwise, which stays
correct around small holes as long as the faces are consistently oriented. A mesh that bounds no volume
has no meaningful mass properties: ``nodtamp.sim.world`` then takes mass, centre of mass and inertia from
its convex hull. Collision shapes are a VHACD convex decomposition of the
(scaled, recentred) mesh, cached by ``collision_obj`` under a hash of the file's bytes and the scale.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import math
from pathlib import Path

import manifold3d
import numpy as np
import trimesh

from nodtamp.errors import InvalidInputError
from nodtamp.shapes.base import GEOMETRY_VERSION, ShapeInstance, _digest

__all__ = ["MESH_FORMATS", "MeshObject"]

# File suffix -> trimesh file type of the formats a MeshObject reads.
MESH_FORMATS = {".obj": "obj", ".stl": "stl"}
# Point-triangle pairs per chunk of the winding-number test (~70 MB of float64 temporaries).
_WINDING_CHUNK_PAIRS = 1_000_000


@dataclasses.dataclass(frozen=True)
class MeshObject(ShapeInstance):
    """An object whose geometry is a mesh file (OBJ or STL).

    Fields:
        path: the file (a relative path is relative to the working directory).
        scale: factor from the file's units to metres (> 0).
        mesh_category: the object's category (``category``), e.g. ``"mug"``: the planner's PDDL type and
            the simulator's density and fixture defaults.
        sha256: hex digest of the file's bytes when it was read (set on construction; compared, so the same
            path with other content is another object).

    Raises ``InvalidInputError`` naming the path for a missing file, a suffix other than ``.obj`` / ``.stl``,
    a file that does not parse or holds no triangles, and a flat (zero-thickness) mesh.
    """

    path: str
    scale: float = 1.0
    mesh_category: str = "object"
    sha256: str = dataclasses.field(default="", init=False, repr=False)

    @property  # type: ignore[override]  # ShapeInstance.category is a class constant; here it is per object
    def category(self) -> str:
        return self.mesh_category

    # --- loading ------------------------------------------------------------------------------------------

    def _validate(self) -> None:
        cls = type(self).__name__
        if not isinstance(self.path, str) or not self.path:
            raise InvalidInputError(f"{cls}.path", repr(self.path), "a path to an .obj or .stl file")
        if not isinstance(self.mesh_category, str) or not self.mesh_category:
            raise InvalidInputError(f"{cls}.mesh_category", repr(self.mesh_category), "a non-empty category name")
        s = self.scale
        if isinstance(s, bool) or not (isinstance(s, (int, float, np.floating)) and math.isfinite(s) and s > 0):
            raise InvalidInputError(f"{cls}.scale", repr(s), "a finite number > 0 (file units -> metres)")
        data = self._read()
        object.__setattr__(self, "sha256", hashlib.sha256(data).hexdigest())
        # Prefill the cached mesh (cached_property reads the instance __dict__), so the file is parsed once.
        self.__dict__["_mesh_cache"] = self._parse(data)

    def _read(self) -> bytes:
        p = Path(self.path).expanduser()
        formats = ", ".join(MESH_FORMATS)
        if p.suffix.lower() not in MESH_FORMATS:
            raise InvalidInputError("mesh file", f"{p} (suffix {p.suffix!r})", f"a mesh file of format {formats}")
        if not p.is_file():
            raise InvalidInputError(
                "mesh file", f"{p}: no such file", f"an existing {formats} file (check the path and its folder)"
            )
        return p.read_bytes()

    def _parse(self, data: bytes) -> trimesh.Trimesh:
        """The file's mesh, scaled and moved into the object frame."""
        p = Path(self.path).expanduser()
        expected = f"an {', '.join(MESH_FORMATS)} file with triangles (export it again as OBJ or STL)"
        try:
            loaded = trimesh.load(io.BytesIO(data), file_type=MESH_FORMATS[p.suffix.lower()], force="mesh")
        except Exception as e:  # the parsers raise anything from ValueError to IndexError on bad bytes
            raise InvalidInputError(
                "mesh file", f"{p}, which does not parse ({type(e).__name__}: {e})", expected
            ) from None
        if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
            raise InvalidInputError("mesh file", f"{p}, which holds no triangles", expected)
        vertices = np.asarray(loaded.vertices, dtype=np.float64) * float(self.scale)
        if not np.isfinite(vertices).all():
            raise InvalidInputError("mesh file", f"{p}, whose vertices are not all finite", expected)
        lo, hi = vertices.min(axis=0), vertices.max(axis=0)
        if np.any(hi - lo <= 0):
            raise InvalidInputError("mesh file", f"{p}, a flat mesh (extent {hi - lo} m)", "a solid object's surface")
        vertices -= np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
        return trimesh.Trimesh(vertices=vertices, faces=np.asarray(loaded.faces), process=False)

    @functools.cached_property
    def _mesh_cache(self) -> trimesh.Trimesh:
        # Reached after unpickling (``__getstate__`` drops the mesh): read the file again, the same bytes.
        data = self._read()
        if hashlib.sha256(data).hexdigest() != self.sha256:
            raise InvalidInputError(
                "mesh file", f"{self.path}, changed since the object was made", "the file it was made from"
            )
        return self._parse(data)

    # --- identity -----------------------------------------------------------------------------------------

    def params(self) -> dict[str, float]:
        """The one numeric parameter, ``scale`` (the geometry is the file's)."""
        return {"scale": float(self.scale)}

    def param_hash(self) -> str:
        """12 hex digits of category, geometry version, the file's sha256 and the scale."""
        return _digest(
            {
                "category": self.category,
                "version": GEOMETRY_VERSION,
                "mesh_sha256": self.sha256,
                "scale": repr(float(self.scale)),
            }
        )

    # --- geometry -----------------------------------------------------------------------------------------

    @property
    def is_volume(self) -> bool:
        """Whether the mesh is a watertight, consistently wound surface of positive volume."""
        return bool(self._mesh_cache.is_volume)

    def _solid(self) -> manifold3d.Manifold:
        """The mesh as a manifold3d solid; only a watertight volume is one."""
        if not self.is_volume:
            raise InvalidInputError(f"mesh of {self.name!r} ({self.path})", "an open surface", "a watertight mesh")
        m = self._mesh_cache
        return manifold3d.Manifold(
            manifold3d.Mesh(
                vert_properties=np.asarray(m.vertices, dtype=np.float32),
                tri_verts=np.asarray(m.faces, dtype=np.uint32),
            )
        )

    def _inside(self, p: np.ndarray) -> np.ndarray:
        mesh = self._mesh_cache
        if mesh.is_volume:
            return np.asarray(mesh.contains(p), dtype=bool)
        return winding_number(mesh, p) > 0.5

    def frames(self) -> dict[str, np.ndarray]:
        """``bottom``: the object frame itself (x-y centre of the bounds, on the lowest point). A mesh file
        has no semantic grasp frames; the planner finds grasps on the perceived cloud."""
        return {"bottom": np.eye(4)}


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalized winding number (N,) of ``mesh`` at (N, 3) points: the summed signed solid angles of its
    triangles over 4 pi (Van Oosterom and Strackee's formula); ~1 inside, ~0 outside a closed or nearly
    closed, outward-wound surface. Costs N x faces triangle evaluations (chunked)."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
    pts = np.asarray(points, dtype=np.float64)
    out = np.empty(len(pts))
    step = max(1, _WINDING_CHUNK_PAIRS // max(1, len(tri)))
    for i in range(0, len(pts), step):
        d = tri[None, :, :, :] - pts[i : i + step, None, None, :]  # (n, F, 3, 3)
        a, b, c = d[:, :, 0], d[:, :, 1], d[:, :, 2]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        num = np.einsum("nfi,nfi->nf", a, np.cross(b, c))
        den = (
            la * lb * lc
            + np.einsum("nfi,nfi->nf", a, b) * lc
            + np.einsum("nfi,nfi->nf", a, c) * lb
            + np.einsum("nfi,nfi->nf", b, c) * la
        )
        out[i : i + step] = 2.0 * np.arctan2(num, den).sum(axis=1) / (4.0 * np.pi)
    return out
