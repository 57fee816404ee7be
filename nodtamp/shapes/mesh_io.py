"""Mesh files: the visual OBJ writer, the convex-decomposition (collision) OBJ writer and reader, VHACD.

Every file is written under a private temporary name and moved into place with ``os.replace``, so a
concurrent reader never sees a half-written file.
"""

from __future__ import annotations

import contextlib
import os
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import trimesh

# VHACD settings: ~0.5-1.5 s per mug / frame / tool at 100k voxels, which resolves 3 mm walls.
VHACD_PARAMS: dict[str, float | int] = {
    "resolution": 100_000,
    "concavity": 0.001,
    "maxNumVerticesPerCH": 64,
    "minVolumePerCH": 0.0001,
}


def default_cache_dir() -> Path:
    """Default directory of cached meshes: ``~/.cache/nodtamp/meshes``."""
    return Path.home() / ".cache" / "nodtamp" / "meshes"


@contextlib.contextmanager
def stdout_silenced() -> Iterator[None]:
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


def write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """Write a plain OBJ (vertices and 1-based triangle indices only) atomically."""
    lines = [f"# nodtamp procedural mesh, {len(mesh.vertices)} vertices, {len(mesh.faces)} faces"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    # os.replace is atomic, so a concurrent reader never sees a half-written file.
    os.replace(tmp, path)


def write_hulls(parts: list[np.ndarray], path: Path) -> None:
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


def run_vhacd(in_path: Path, out_path: Path, label: str) -> None:
    """Convex-decompose the OBJ ``in_path`` with ``pybullet.vhacd`` into ``out_path`` (atomically).

    ``label`` names the object in the error raised when VHACD writes no hulls.
    """
    cache_dir = out_path.parent
    token = uuid.uuid4().hex
    # VHACD writes to a private temporary name first, so concurrent callers never read partial files.
    tmp_out = cache_dir / f".{out_path.stem}.{token}.obj"
    log_path = cache_dir / f".{out_path.stem}.{token}.log"
    try:
        with stdout_silenced():
            # Imported lazily and silenced: pybullet prints a banner, and only VHACD meshes need it.
            import pybullet

            pybullet.vhacd(str(in_path), str(tmp_out), str(log_path), **VHACD_PARAMS)
        if not tmp_out.exists() or tmp_out.stat().st_size == 0:
            raise RuntimeError(f"VHACD wrote no convex hulls for {label}")
        os.replace(tmp_out, out_path)
    finally:
        tmp_out.unlink(missing_ok=True)
        log_path.unlink(missing_ok=True)
