"""Tests of nodtamp.shapes: meshes, analytic occupancy, frames, splits, files."""

from __future__ import annotations

import dataclasses
import pickle
import re
import time

import numpy as np
import pytest
import trimesh

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.shapes import (
    FAMILIES,
    Cabinet,
    CabinetFamily,
    MugFamily,
    ShapeInstance,
    Stand,
    get_family,
    toolhang_set,
)
from nodtamp.shapes.mesh_io import load_convex_hulls
from nodtamp.shapes.mug import visibly_different

CATEGORIES = ["mug", "bowl", "bin", "cabinet", "stand", "frame", "tool"]
EXPECTED_FRAMES = {
    "mug": {"handle_grasp", "rim_grasp", "bottom"},
    "bowl": {"rim_grasp", "bottom", "interior"},
    "bin": {"bottom", "interior", "rim"},
    "cabinet": {"interior", "opening", "bottom"},
    "stand": {"hole", "bottom"},
    "frame": {"peg_tip", "grasp", "hook"},
    "tool": {"ring", "grasp", "bottom"},
}


def some_instances(category: str) -> list[ShapeInstance]:
    """Demo, one random sample and two held-out instances of a category."""
    family = FAMILIES[category]
    return [family.demo_instance(), family.sample(np.random.default_rng(7)), *family.test_instances()[:2]]


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ T[:3, :3].T + T[:3, 3]


def surface_points(instance: ShapeInstance, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    mesh = instance.mesh()
    points, face_index = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return points, mesh.face_normals[face_index]


# --------------------------------------------------------------------------------------------------------
# registry and errors


def test_registry_has_all_categories() -> None:
    assert list(FAMILIES) == CATEGORIES
    for name, family in FAMILIES.items():
        assert get_family(name) is family
        assert family.category == name
        assert family.demo_instance().category == name


def test_unknown_category_names_input_and_valid_choices() -> None:
    with pytest.raises(UnknownNameError) as info:
        get_family("cup")
    message = str(info.value)
    assert "'cup'" in message
    for name in CATEGORIES:
        assert repr(name) in message


@pytest.mark.parametrize(
    "bad", [np.zeros((5, 2)), np.zeros(3), np.zeros((2, 3, 1)), np.array([[0.0, np.nan, 0.0]]), "abc"]
)
def test_occupancy_rejects_bad_points(bad: object) -> None:
    with pytest.raises(InvalidInputError) as info:
        FAMILIES["mug"].demo_instance().occupancy(bad)
    assert "points" in str(info.value)


def test_unknown_frame_name_lists_valid_frames() -> None:
    with pytest.raises(UnknownNameError) as info:
        FAMILIES["mug"].demo_instance().frame("handle")
    assert "'handle_grasp'" in str(info.value)


def test_invalid_parameters_are_rejected() -> None:
    demo = FAMILIES["mug"].demo_instance()
    with pytest.raises(InvalidInputError, match="top_radius"):
        dataclasses.replace(demo, top_radius=0.03)
    with pytest.raises(InvalidInputError, match="handle z-range"):
        dataclasses.replace(demo, handle_height_frac=0.8)
    with pytest.raises(InvalidInputError, match="height"):
        dataclasses.replace(demo, height=-0.1)
    with pytest.raises(InvalidInputError, match="clearance"):
        Cabinet.for_mug(demo, clearance=0.03)
    with pytest.raises(InvalidInputError, match="hole_radius"):
        Stand(plate_width=0.14, post_width=0.04, post_height=0.09, hole_radius=0.02)
    with pytest.raises(UnknownNameError, match="split"):
        toolhang_set(0, "val")
    with pytest.raises(InvalidInputError, match="source"):
        toolhang_set(99)


# --------------------------------------------------------------------------------------------------------
# meshes and occupancy


@pytest.mark.parametrize("category", CATEGORIES)
def test_meshes_are_watertight_volumes_on_the_ground(category: str) -> None:
    for instance in some_instances(category):
        mesh = instance.mesh()
        assert mesh.is_watertight and mesh.is_volume, instance
        assert abs(mesh.bounds[0, 2]) < 1e-9, (instance.name, mesh.bounds)
        if category == "bowl":  # axisymmetric: centred on the z-axis
            assert np.allclose(mesh.bounds[0, :2], -mesh.bounds[1, :2], atol=1e-4)
        if category == "mug":  # body axis on the z-axis, handle towards +x
            assert mesh.bounds[0, 0] == pytest.approx(-instance.top_radius, abs=1e-4)
            assert mesh.bounds[1, 0] == pytest.approx(instance.handle_reach, abs=1e-4)


def test_mesh_is_cached_and_returned_as_a_copy() -> None:
    mug = FAMILIES["mug"].test_instances()[3]
    first = mug.mesh()
    assert "_mesh_cache" in vars(mug)  # built once, kept on the instance
    second = mug.mesh()
    first.apply_translation([1.0, 0.0, 0.0])
    assert np.allclose(second.bounds, mug.mesh().bounds)
    assert not np.allclose(first.bounds, second.bounds)


@pytest.mark.parametrize("category", CATEGORIES)
def test_occupancy_matches_mesh_away_from_the_surface(category: str) -> None:
    """Analytic occupancy == mesh inside test for points > 1 mm from the mesh surface."""
    instance = FAMILIES[category].demo_instance()
    mesh = instance.mesh()
    rng = np.random.default_rng(1)
    lo, hi = mesh.bounds[0] - 0.005, mesh.bounds[1] + 0.005
    uniform = rng.uniform(lo, hi, (400, 3))
    # Points near the surface probe the thin features (walls, bars, the hole) the uniform ones often miss.
    surface, normals = surface_points(instance, 400, seed=1)
    near = surface + normals * rng.uniform(-0.004, 0.004, (len(surface), 1))
    points = np.vstack([uniform, near])
    signed = trimesh.proximity.signed_distance(mesh, points)  # > 0 inside, via mesh.contains
    far = np.abs(signed) > 0.001
    occupied = instance.occupancy(points)
    assert far.sum() > 400 and (signed[far] > 0).sum() > 50
    agreement = np.mean(occupied[far] == (signed[far] > 0))
    assert agreement >= 0.998, f"{instance.name}: {agreement:.4f}"


@pytest.mark.parametrize("category", CATEGORIES)
def test_faceting_error_below_half_a_millimetre(category: str) -> None:
    """Points 0.5 mm outside / inside the mesh surface are outside / inside the analytic shape."""
    for instance in some_instances(category):
        points, normals = surface_points(instance, 3000)
        outside = instance.occupancy(points + 0.0005 * normals)
        inside = instance.occupancy(points - 0.0005 * normals)
        # a few samples sit within 0.5 mm of an edge, where offsetting crosses another face
        assert outside.mean() <= 0.005 and inside.mean() >= 0.995, instance.name


def test_occupancy_is_fast() -> None:
    points = np.random.default_rng(0).uniform(-0.15, 0.25, (100_000, 3))
    for category in CATEGORIES:
        instance = FAMILIES[category].demo_instance()
        instance.occupancy(points[:10])  # warm-up
        start = time.perf_counter()
        result = instance.occupancy(points)
        elapsed = time.perf_counter() - start
        assert result.shape == (100_000,) and result.dtype == bool
        # not a performance figure: this only catches a fall back to trimesh's ray-cast `contains`
        # (about 5 s per 10^5 points), so the bound is far above the analytic occupancy's time
        assert elapsed < 2.0, f"{category}: {elapsed:.3f} s"


# --------------------------------------------------------------------------------------------------------
# families and splits


@pytest.mark.parametrize("category", CATEGORIES)
def test_splits_are_deterministic_and_held_out(category: str) -> None:
    family = FAMILIES[category]
    train, test = family.train_instances(), family.test_instances()
    assert len(train) >= 20 and len(test) == 9
    assert train[0] == family.demo_instance()
    assert all(t not in train for t in test)
    names = [i.name for i in train + test]
    assert len(set(names)) == len(names)
    fresh = type(family)()
    assert fresh.train_instances() == train and fresh.test_instances() == test
    assert family.sample(np.random.default_rng(3)) == family.sample(np.random.default_rng(3))


@pytest.mark.parametrize("category", ["mug", "stand"])
def test_more_training_instances_keep_the_test_split_held_out(category: str) -> None:
    from nodtamp.shapes.family import relative_difference

    family = FAMILIES[category]
    train, test = family.train_instances(), family.test_instances()
    more = family.more_train_instances(len(train) + 12)
    assert more[: len(train)] == train and len(more) == len(train) + 12
    assert len({m.name for m in more}) == len(more)
    for extra in more[len(train):]:
        assert all(relative_difference(extra, t) >= 0.05 for t in test)
    assert type(family)().more_train_instances(len(train) + 12) == more  # deterministic
    assert family.test_instances() == test  # the test split does not follow the training set's size
    with pytest.raises(ValueError, match="at least"):
        family.more_train_instances(len(train) - 1)


def test_held_out_mugs() -> None:
    family = MugFamily()
    demo, train, test = family.demo_instance(), family.train_instances(), family.test_instances()
    assert len(train) == 24 and train[0] == demo and train[0].name == "mug_demo"
    assert len(test) == 9
    for mug in test:
        assert mug != demo and visibly_different(mug, demo)
        assert all(mug != other for other in train)
    heights = np.array([m.height for m in test])
    assert heights.min() >= 0.06 and heights.max() <= 0.11
    assert heights.min() < 0.068 and heights.max() > 0.102  # short and tall mugs are both held out


def test_mug_handles_stay_within_the_body_height() -> None:
    family = MugFamily()
    for mug in family.train_instances() + family.test_instances():
        centre = mug.handle_centre
        assert centre[2] - mug.handle_half_height >= 0 and centre[2] + mug.handle_half_height <= mug.height
        assert mug.top_radius >= mug.bottom_radius and mug.top_radius <= 1.25 * mug.bottom_radius + 1e-12
        assert 0.003 <= mug.wall <= 0.006 and 0.004 <= mug.handle_bar_radius <= 0.007


def test_instances_pickle_without_their_mesh_cache() -> None:
    mug = FAMILIES["mug"].demo_instance()
    mug.mesh()
    copy = pickle.loads(pickle.dumps(mug))
    assert copy == mug and copy.name == mug.name
    assert "_mesh_cache" not in copy.__dict__


# --------------------------------------------------------------------------------------------------------
# frames


@pytest.mark.parametrize("category", CATEGORIES)
def test_frames_are_proper_rigid_transforms(category: str) -> None:
    for instance in some_instances(category):
        frames = instance.frames()
        assert set(frames) == EXPECTED_FRAMES[category]
        for name, T in frames.items():
            assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1]), name
            R = T[:3, :3]
            assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        assert np.allclose(frames.get("bottom", np.eye(4)), np.eye(4))


def jaw_points(T: np.ndarray, half_gap: float) -> np.ndarray:
    """Points where the two fingertips sit, +-half_gap along the closing (y) axis of a grasp frame."""
    return np.array([T[:3, 3] + half_gap * T[:3, 1], T[:3, 3] - half_gap * T[:3, 1]])


def test_mug_handle_grasp_is_inside_the_handle() -> None:
    family = MugFamily()
    for mug in [family.demo_instance(), *family.test_instances()]:
        T = mug.frame("handle_grasp")
        p = T[:3, 3]
        assert mug.occupancy(p[None])[0]
        assert np.hypot(p[0], p[1]) > mug.outer_radius(p[2]) + mug.handle_bar_radius  # outside the body
        assert 20 <= np.degrees(np.arctan2(p[2] - mug.handle_centre[2], p[0] - mug.handle_centre[0])) <= 50
        to_centre = (mug.handle_centre - p) / np.linalg.norm(mug.handle_centre - p)
        assert np.allclose(T[:3, 2], to_centre) and T[0, 2] < 0 and T[2, 2] < 0
        assert np.allclose(T[:3, 1], [0, 1, 0])
        assert not mug.occupancy(jaw_points(T, mug.handle_bar_radius + 0.002)).any()


def test_mug_rim_grasp_pinches_the_wall() -> None:
    family = MugFamily()
    for mug in [family.demo_instance(), *family.test_instances()]:
        T = mug.frame("rim_grasp")
        p = T[:3, 3]
        assert mug.occupancy(p[None])[0]
        assert p[0] < 0 and p[1] == 0 and p[2] == pytest.approx(mug.height - 0.012)
        assert np.allclose(T[:3, 2], [0, 0, -1]) and np.allclose(T[:3, 1], [1, 0, 0])
        assert not mug.occupancy(jaw_points(T, mug.wall / 2 + 0.002)).any()


def test_bowl_rim_grasp_and_interior() -> None:
    bowl = FAMILIES["bowl"].demo_instance()
    T = bowl.frame("rim_grasp")
    assert bowl.occupancy(T[:3, 3][None])[0]
    assert np.allclose(T[:3, 2], [0, 0, -1])
    assert not bowl.occupancy(jaw_points(T, bowl.wall / 2 + 0.002)).any()
    interior = bowl.frame("interior")[:3, 3]
    assert bowl.occupancy((interior - [0, 0, 0.001])[None])[0]  # floor just below
    assert not bowl.occupancy((interior + [0, 0, 0.001])[None])[0]


def test_bin_frames() -> None:
    box = FAMILIES["bin"].demo_instance()
    frames = box.frames()
    assert box.occupancy((frames["interior"][:3, 3] - [0, 0, 0.001])[None])[0]
    assert not box.occupancy(np.array([frames["interior"][:3, 3] + [0, 0, 0.001], frames["rim"][:3, 3]])).any()


def test_cabinet_holds_its_mug_at_any_yaw_but_no_top_down_hand() -> None:
    mugs = MugFamily()
    pairs = [(CabinetFamily().demo_instance(), mugs.demo_instance())]
    pairs += list(zip(CabinetFamily().test_instances(), mugs.test_instances(), strict=True))
    for cabinet, mug in pairs:
        assert cabinet == Cabinet.for_mug(mug)
        assert mug.height < cabinet.interior_height <= mug.height + 0.015 + 1e-12
        points, _ = surface_points(mug, 1500)
        points = np.vstack([points, mug.mesh().vertices])
        for yaw in np.radians([0, 90, 180, 270, 33]):
            c, s = np.cos(yaw), np.sin(yaw)
            T_mug = np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
            placed = transform(cabinet.frame("interior") @ T_mug, points)
            assert not cabinet.occupancy(placed).any(), (cabinet.name, yaw)


def test_cabinet_opening_faces_minus_x() -> None:
    cabinet = CabinetFamily().demo_instance()
    T = cabinet.frame("opening")
    assert np.allclose(T[:3, 2], [1, 0, 0])
    assert T[0, 3] == pytest.approx(cabinet.bounds[0, 0])
    path = T[:3, 3] + np.outer(np.linspace(-0.05, cabinet.interior_depth - 0.001, 50), T[:3, 2])
    assert not cabinet.occupancy(path).any()  # a free straight path in through the opening
    assert cabinet.occupancy((T[:3, 3] + (cabinet.interior_depth + 0.005) * T[:3, 2])[None])[0]  # back wall


# --------------------------------------------------------------------------------------------------------
# files


def test_export_obj_round_trips(tmp_path) -> None:
    mug = FAMILIES["mug"].demo_instance()
    path = mug.export_obj(tmp_path)
    assert re.fullmatch(r"mug_demo-[0-9a-f]{12}\.obj", path.name)
    loaded = trimesh.load(path, process=False, force="mesh")
    assert len(loaded.faces) == len(mug.mesh().faces)
    assert np.allclose(loaded.bounds, mug.bounds, atol=1e-8)


def test_collision_obj_is_cached(tmp_path) -> None:
    frame = FAMILIES["mug"].demo_instance()  # VHACD (mugs are the family without exact hulls), ~1 s
    path = frame.collision_obj(tmp_path)
    assert path.exists() and path.parent == tmp_path
    mtime = path.stat().st_mtime_ns
    again = frame.collision_obj(tmp_path)
    assert again == path and path.stat().st_mtime_ns == mtime  # not rewritten
    hulls = load_convex_hulls(path)
    assert len(hulls) >= 1 and all(h.is_convex for h in hulls)
    # the hulls cover the object (body and handle)
    points, normals = surface_points(frame, 500)
    covered = np.zeros(len(points), dtype=bool)
    for hull in hulls:
        covered |= hull.contains(points - 0.001 * normals)
    assert covered.mean() > 0.95


def test_ood_mugs_lie_outside_the_training_ranges():
    from nodtamp.shapes.mug import OOD_VARIANTS

    fam = get_family("mug")
    train = fam.train_instances()
    ood = fam.ood_instances()
    assert len(ood) == len(OOD_VARIANTS) >= 9
    for mug, (kind, changes) in zip(ood, OOD_VARIANTS, strict=True):
        assert kind in mug.name
        p = mug.params()
        for key, (lo, hi) in changes.items():
            assert lo <= p[key] <= hi
        # the replaced parameter is outside every training mug's value range for at least one key
        outside = [k for k in changes
                   if p[k] > max(t.params()[k] for t in train) or p[k] < min(t.params()[k] for t in train)]
        assert outside, kind
    assert [m.name for m in ood] == [m.name for m in fam.ood_instances()]  # fixed, not redrawn
