"""Objects from mesh files (nodtamp.shapes.MeshObject): loading, frames, occupancy, cached collision shapes,
errors naming the file, scene specs with a ``mesh`` key, and a mesh-file mug solved and executed."""

from __future__ import annotations

import json
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

import nodtamp
from nodtamp.errors import InvalidInputError, NodTampError, PDDLError
from nodtamp.plan import Status
from nodtamp.planning import load_problem
from nodtamp.shapes import MeshObject, get_family
from nodtamp.shapes.mesh_io import load_convex_hulls
from nodtamp.sim import World
from nodtamp.tasks import make_backend, make_scene
from nodtamp.tasks.scene import Scene, instance_from_dict, instance_to_dict

ROOT = Path(__file__).resolve().parents[1]
TABLETOP = ROOT / "domains" / "tabletop"

PROBLEM = """(define (problem mesh_mug)
  (:domain tabletop)
  (:objects mug - mug bin - bin)
  (:init (handempty))
  (:goal (in mug bin)))
"""


def _mug(k: int = 2):
    return get_family("mug").test_instances()[k]


def _offset(mug) -> np.ndarray:
    """The procedural mug's frame in the mesh object's frame is shifted by its x-y bounds centre."""
    lo, hi = mug.bounds
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A watertight mug OBJ (a held-out procedural mug, in millimetres and lifted off z = 0) and an open
    STL of the same mug with 12 faces deleted."""
    d = tmp_path_factory.mktemp("meshes")
    mesh = _mug().mesh()
    mm = mesh.copy()
    mm.apply_translation((0.1, -0.2, 0.3))
    mm.apply_scale(1000.0)
    mm.export(d / "mug_mm.obj")
    open_mesh = mesh.copy()
    open_mesh.update_faces(np.arange(12, len(open_mesh.faces)))
    open_mesh.export(d / "mug_open.stl")
    return d


@pytest.fixture(scope="module")
def points():
    """(600, 3) points in the procedural mug's frame: 300 in its bounds (+1 cm) and 300 1.5 mm in front of or
    behind its surface (the thin walls make most uniform points outside)."""
    rng = np.random.default_rng(0)
    mesh = _mug().mesh()
    near, faces = trimesh.sample.sample_surface(mesh, 300, seed=0)
    near = near + mesh.face_normals[faces] * rng.choice([-0.0015, 0.0015], size=(300, 1))
    return np.concatenate([rng.uniform(mesh.bounds[0] - 0.01, mesh.bounds[1] + 0.01, size=(300, 3)), near])


def test_watertight_obj_loads_scaled_into_the_shape_frame(files, points):
    mug = _mug()
    obj = MeshObject(str(files / "mug_mm.obj"), 0.001, mesh_category="mug", name="m")
    assert obj.category == "mug" and obj.name == "m" and obj.is_volume
    lo, hi = obj.bounds
    assert lo[2] == pytest.approx(0.0, abs=1e-12)
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0.0, atol=1e-12)
    assert np.allclose(hi - lo, np.ptp(mug.bounds, axis=0), atol=1e-6)
    assert obj.mesh().volume == pytest.approx(mug.mesh().volume, rel=1e-4)
    assert set(obj.frames()) == {"bottom"} and np.array_equal(obj.frame("bottom"), np.eye(4))
    truth = mug.occupancy(points)
    inside = obj.occupancy(points - _offset(mug))
    assert 0.2 < truth.mean() < 0.8 and (inside == truth).mean() > 0.99
    assert obj.params() == {"scale": 0.001}


def test_open_stl_occupancy_is_the_winding_number(files, points):
    mug = _mug()
    obj = MeshObject(str(files / "mug_open.stl"), mesh_category="mug")
    assert not obj.is_volume and obj.name.startswith("mug_")
    assert obj.bounds[0][2] == pytest.approx(0.0, abs=1e-12)
    inside = obj.occupancy(points - _offset(mug))
    assert (inside == mug.occupancy(points)).mean() > 0.97
    with pytest.raises(InvalidInputError, match="watertight"):
        obj._solid()  # an open surface is no manifold solid


def test_open_mesh_in_the_world_takes_mass_from_its_hull(files, tmp_path):
    obj = MeshObject(str(files / "mug_open.stl"), mesh_category="mug")
    with World(mesh_cache_dir=tmp_path) as world:
        rec = world.add_object(obj, np.eye(4), name="open_mug")
    hull = obj.mesh().convex_hull
    assert rec.mass == pytest.approx(hull.volume * 1500.0)
    assert np.allclose(rec.T_obj_com[:3, 3], hull.center_mass)


def test_collision_obj_is_cached_per_file_content_and_scale(files, tmp_path):
    src = files / "mug_mm.obj"
    obj = MeshObject(str(src), 0.001, mesh_category="mug")
    path = obj.collision_obj(tmp_path)  # VHACD, ~1 s
    mtime = path.stat().st_mtime_ns
    hulls = load_convex_hulls(path)
    assert len(hulls) >= 1 and all(h.is_convex for h in hulls)
    lo, hi = np.min([h.bounds[0] for h in hulls], axis=0), np.max([h.bounds[1] for h in hulls], axis=0)
    assert np.allclose(lo, obj.bounds[0], atol=0.005) and np.allclose(hi, obj.bounds[1], atol=0.005)
    assert obj.collision_obj(tmp_path) == path and path.stat().st_mtime_ns == mtime  # not rerun
    copy = tmp_path / "elsewhere.obj"
    shutil.copy(src, copy)
    same = MeshObject(str(copy), 0.001, mesh_category="mug")
    assert same.param_hash() == obj.param_hash() and same.collision_obj(tmp_path) == path
    assert path.stat().st_mtime_ns == mtime
    assert MeshObject(str(src), 0.0011, mesh_category="mug").collision_hash() != obj.collision_hash()
    _mug(5).mesh().export(copy)  # other content at the same path
    other = MeshObject(str(copy), 0.001, mesh_category="mug")
    assert other.sha256 != same.sha256 and other.param_hash() != same.param_hash() and other != same
    # An object made from the old content (pickled, e.g. for a worker) refuses the changed file.
    revived = pickle.loads(pickle.dumps(same))
    with pytest.raises(InvalidInputError, match="changed since"):
        revived.mesh()


def test_instance_dict_round_trip(files):
    obj = MeshObject(str(files / "mug_open.stl"), 1.0, mesh_category="mug", name="cup")
    d = instance_to_dict(obj)
    assert d == {"category": "mug", "name": "cup", "mesh": str(files / "mug_open.stl"), "scale": 1.0}
    back = instance_from_dict(json.loads(json.dumps(d)))
    assert isinstance(back, MeshObject) and back == obj and back.name == "cup" and back.category == "mug"
    assert back.param_hash() == obj.param_hash()


def test_bad_mesh_files_name_the_path_and_the_formats(tmp_path):
    missing = tmp_path / "nowhere" / "cup.obj"
    with pytest.raises(InvalidInputError, match=r"nowhere/cup\.obj: no such file; expected an existing \.obj, \.stl"):
        MeshObject(str(missing), mesh_category="mug")
    garbage = tmp_path / "garbage.obj"
    garbage.write_text("this is not a mesh\n")
    with pytest.raises(InvalidInputError, match=r"garbage\.obj, which holds no triangles; expected an \.obj, \.stl"):
        MeshObject(str(garbage), mesh_category="mug")
    binary = tmp_path / "garbage.stl"
    binary.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(InvalidInputError, match=r"garbage\.stl"):
        MeshObject(str(binary), mesh_category="mug")
    ply = tmp_path / "cup.ply"
    trimesh.creation.box().export(ply)
    with pytest.raises(InvalidInputError, match=r"cup\.ply \(suffix '\.ply'\); expected a mesh file of format \.obj"):
        MeshObject(str(ply), mesh_category="mug")
    flat = tmp_path / "flat.obj"
    flat.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(InvalidInputError, match="flat mesh"):
        MeshObject(str(flat), mesh_category="mug")
    with pytest.raises(InvalidInputError, match="scale"):
        MeshObject(str(garbage), 0.0, mesh_category="mug")
    with pytest.raises(NodTampError, match="mesh_category"):
        MeshObject(str(garbage), 1.0, mesh_category="")


def _write_problem(folder: Path, mug: dict, stem: str = "mesh_mug") -> Path:
    """A problem ``(in mug bin)`` with a scene spec whose mug is ``mug`` (keys merged over placement ranges
    where the rim grasp and the drop into the bin are reachable) and a held-out procedural bin."""
    spec = {
        "format_version": 1,
        "domain": str(TABLETOP),
        "objects": [
            {"name": "bin", "category": "bin", "instance": "test",
             "x": [0.58, 0.64], "y": [-0.28, -0.20], "yaw_deg": [-10, 10]},
            {"name": "mug", "category": "mug", "x": [0.38, 0.44], "y": [-0.06, 0.04], "yaw_deg": [60, 120], **mug},
        ],
    }  # fmt: skip
    (folder / f"{stem}.scene.json").write_text(json.dumps(spec, indent=1))
    (folder / f"{stem}.pddl").write_text(PROBLEM)
    return folder / f"{stem}.pddl"


def test_scene_spec_mesh_key_is_checked_at_parse_time(tmp_path):
    (tmp_path / "meshes").mkdir()
    _mug().mesh().export(tmp_path / "meshes" / "cup.obj")
    p = load_problem(_write_problem(tmp_path, {"mesh": "meshes/cup.obj", "scale": 1.0}))
    o = p.scene_spec.object("mug")
    assert o.mesh == str((tmp_path / "meshes" / "cup.obj").resolve()) and o.scale == 1.0 and o.instance is None
    bad = [
        ({"mesh": "meshes/nope.obj"}, r"mesh of 'mug': no file .*meshes/nope\.obj; give a path relative to this spec"),
        ({"mesh": "meshes/cup.ply"}, r"mesh of 'mug' must be a \.obj or \.stl file at 'meshes/cup\.ply'"),
        ({"mesh": "meshes/cup.obj", "scale": -2}, r"scale of 'mug' must be a number > 0"),
        ({"scale": 2}, r"scale of 'mug' is for an object made from a mesh file"),
        ({"mesh": "meshes/cup.obj", "instance": "test"}, r"give 'mug' either 'mesh' \(a mesh file\) or 'instance'"),
    ]
    for keys, pattern in bad:
        with pytest.raises(PDDLError, match=r"bad\.scene\.json:\d+: " + pattern):
            load_problem(_write_problem(tmp_path, keys, "bad"))


def test_a_mesh_that_does_not_parse_is_named_when_the_scene_is_made(tmp_path):
    (tmp_path / "cup.stl").write_text("solid nothing\nendsolid nothing\n")
    problem = load_problem(_write_problem(tmp_path, {"mesh": "cup.stl"}))  # the file exists: parsing passes
    with pytest.raises(InvalidInputError, match=r"cup\.stl, which holds no triangles"):
        make_scene(problem, 0)


def test_a_scene_with_a_mesh_file_mug_solves_and_executes(tmp_path):
    """The issue's done-when: a held-out mug exported to an OBJ (in centimetres) is the scene's mug; the
    planner sees only its perceived cloud, and the simulator judges the mug in the bin."""
    cup = _mug(4).mesh()
    cup.apply_scale(100.0)
    cup.export(tmp_path / "cup.obj")
    problem = load_problem(_write_problem(tmp_path, {"mesh": "cup.obj", "scale": 0.01}))
    seed = 0
    scene = make_scene(problem, seed)
    inst = scene.object("mug").instance
    assert isinstance(inst, MeshObject) and inst.category == "mug"
    assert Scene.from_dict(json.loads(json.dumps(scene.to_dict()))).object("mug").instance == inst
    sol = nodtamp.solve(problem, seed=seed, backend=make_backend(problem, seed))
    try:
        assert sol.status is Status.SOLVED, sol.messages
        out = sol.execute()
        assert out.success, out.messages
    finally:
        sol.close()
