"""Skills: segmentation of the shipped demos, bad demo files, skill records, the feature cache, adaptation."""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from nodtamp.errors import DemoFormatError, InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, make_pose, pose_distance
from nodtamp.ndf import NDFModel, descriptor, gripper_query_points, load_model
from nodtamp.ndf.training import WEIGHTS_DIR
from nodtamp.perception import PointCloud
from nodtamp.skills import (
    GRIPPER,
    HAND_OBJECT,
    OBJECT_OBJECT,
    AdaptationError,
    AdaptSettings,
    Constraint,
    Skill,
    SkillConfig,
    SkillLibrary,
    adapt_sequence,
    adapt_skill,
    extract_skill,
    read_demo,
    segment_demo,
)
from nodtamp.tasks.task import rot_z

torch.set_num_threads(1)

DEMO_DIR = Path(__file__).resolve().parents[1] / "domains" / "tabletop" / "demos"
EXPECTED = {
    "mug_handle_cabinet": [
        ("pick", "mug_handle_pick", HAND_OBJECT, ("mug",)),
        ("insert", "mug_cabinet_insert", OBJECT_OBJECT, ("mug", "cabinet")),
    ],
    "mug_rim_bin": [
        ("pick", "mug_rim_pick", HAND_OBJECT, ("mug",)),
        ("place", "mug_bin_place", OBJECT_OBJECT, ("mug", "bin")),
    ],
    "frame_stand": [
        ("pick", "frame_pick", HAND_OBJECT, ("frame",)),
        ("insert", "frame_stand_insert", OBJECT_OBJECT, ("frame", "stand")),
    ],
    "tool_hang": [
        ("pick", "tool_pick", HAND_OBJECT, ("tool",)),
        ("hang", "tool_hang", OBJECT_OBJECT, ("tool", "frame")),
    ],
}
# A rigid move of the whole scene: yaw 40 degrees and a shift on the table.
A_RIGID = make_pose(rot_z(0.7), np.array([0.08, -0.12, 0.0]))


@pytest.fixture(scope="module")
def demos():
    return {name: read_demo(DEMO_DIR / f"{name}.npz") for name in EXPECTED}


def _copy_demo(name: str, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for ext in (".npz", ".json"):
        shutil.copy(DEMO_DIR / f"{name}{ext}", out / f"{name}{ext}")
    return out / f"{name}.npz"


def _moved_clouds(demo, A: np.ndarray) -> dict[str, PointCloud]:
    return {n: PointCloud(n, c.category, c.points @ A[:3, :3].T + A[:3, 3]) for n, c in demo.clouds.items()}


# ----------------------------------------------------------------------------------------------- segmentation


@pytest.mark.parametrize("name", list(EXPECTED))
def test_segmentation_of_shipped_demos(demos, name):
    demo = demos[name]
    segs = segment_demo(demo)
    got = [(s.name, s.label, s.mode, s.objects) for s in segs]
    assert got == EXPECTED[name]
    closed = demo.steps.gripper_closed
    for s, label in zip(segs, demo.skills, strict=True):
        # 20 rows unless the demonstrator's label sets the skill's own horizon (the tool's hang: 150).
        assert len(s) == label.get("horizon", 20) and s.end == s.switch == label["end"]
        assert closed[s.end] != closed[s.end - 1]  # the segment ends at a gripper switch
    pick, place = segs
    assert place.grasp_row == pick.switch
    # Untrimmed and a longer horizon.
    full = segment_demo(demo, horizon=None)
    assert [(s.start, s.end) for s in full] == [(0, pick.end), (pick.end, place.end)]
    assert len(segment_demo(demo, horizon=50)[0]) == 50


def test_a_skill_label_sets_its_own_horizon(demos):
    demo = demos["tool_hang"]
    assert demo.skills[1]["horizon"] == 150
    assert [len(s) for s in segment_demo(demo)] == [20, 150]
    assert [len(s) for s in segment_demo(demo, horizon=30)] == [30, 150]  # the label asks for more
    assert [len(s) for s in segment_demo(demo, horizon=200)] == [81, 200]
    unlabelled = dataclasses.replace(demo, skills=tuple({k: v for k, v in d.items() if k != "horizon"}
                                                        for d in demo.skills))
    assert [len(s) for s in segment_demo(unlabelled)] == [20, 20]


def test_segmentation_does_not_need_the_demonstrator_labels(demos):
    for name, expected in EXPECTED.items():
        segs = segment_demo(dataclasses.replace(demos[name], skills=()))
        assert [(s.name, s.mode, s.objects) for s in segs] == [(e[0], e[2], e[3]) for e in expected]
        assert segs[0].label == f"{name}_0_pick"


def _rewrite(src: Path, out: Path, *, arrays=None, drop_arrays=(), meta=None, drop_meta=()) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    with np.load(src.with_suffix(".npz")) as z:
        data = {k: z[k] for k in z.files if k not in drop_arrays}
    data.update(arrays or {})
    np.savez(out / src.with_suffix(".npz").name, **data)
    m = json.loads(src.with_suffix(".json").read_text())
    for k in drop_meta:
        m.pop(k)
    m.update(meta or {})
    (out / src.with_suffix(".json").name).write_text(json.dumps(m))
    return out / src.with_suffix(".npz").name


def test_bad_demo_files_fail_clearly(tmp_path):
    src = DEMO_DIR / "mug_rim_bin.npz"
    with np.load(src) as z:
        T = len(z["time_s"])
        fc = z["finger_contacts"]
    cases = {
        "missing_field": (dict(drop_meta=("object_names",)), "object_names"),
        "missing_array": (dict(drop_arrays=("gripper_closed",)), "gripper_closed"),
        "bad_shape": (dict(arrays={"finger_contacts": fc[:, :, :1]}), "finger_contacts"),
        "no_switch": (dict(arrays={"gripper_closed": np.zeros(T, dtype=bool)}), "never switches"),
        "no_cloud": (dict(drop_arrays=("cloud/bin",)), "cloud"),
        "empty_grasp": (dict(arrays={"finger_contacts": np.zeros_like(fc)}), "touch no object"),
        "bad_horizon": (dict(meta={"skills": [{"name": "mug_rim_pick", "horizon": 0}]}), "skills[0].horizon"),
    }
    for case, (kw, needle) in cases.items():
        path = _rewrite(src, tmp_path / case, **kw)
        with pytest.raises(DemoFormatError) as e:
            segment_demo(read_demo(path), path=str(path))
        msg = str(e.value)
        assert needle in msg and str(tmp_path / case) in msg, (case, msg)
    with pytest.raises(DemoFormatError, match="not found"):
        read_demo(tmp_path / "nothing_here.npz")
    with pytest.raises(InvalidInputError):
        segment_demo(read_demo(src), horizon=0)


# ----------------------------------------------------------------------------------------------- skills


def test_skill_records(demos, small_model):
    demo = demos["mug_handle_cabinet"]
    pick_seg, ins_seg = segment_demo(demo)
    pick = extract_skill(demo, pick_seg, lambda c: small_model)
    ins = extract_skill(demo, ins_seg, lambda c: small_model)
    assert isinstance(pick, Skill) and dataclasses.is_dataclass(pick)
    with pytest.raises(dataclasses.FrozenInstanceError):
        pick.name = "x"  # type: ignore[misc]
    D = small_model.descriptor_dim
    assert pick.traj.shape == (20, 4, 4) and pick.features.shape == (20, 200 * D)
    np.testing.assert_allclose(pick.traj, demo.steps.T_world_ee[pick_seg.start : pick_seg.end])
    z = descriptor(small_model, np.array(demo.clouds["mug"].points), pick.traj, gripper_query_points(200))
    np.testing.assert_allclose(pick.features, z, atol=1e-6)
    assert pick.pre == () and [c.pair for c in pick.eff] == [(GRIPPER, "mug")]
    assert ins.params == ("mug", "cabinet") and ins.held == "mug" and ins.target == "cabinet"
    assert [c.pair for c in ins.pre] == [(GRIPPER, "mug")] and [c.pair for c in ins.eff] == [
        ("mug", "cabinet")
    ]
    assert ins.removes == ((GRIPPER, "mug"),)
    # The insert needs exactly the grasp its own demo's pick made.
    assert ins.pre[0].distance(pick.eff[0]) < 1e-4
    # The query frame: centroid frame of the mug's cloud at grasp time, carried rigidly by the hand.
    mean = demo.clouds["mug"].points.astype(float).mean(0)
    np.testing.assert_allclose(ins.T_world_query0[:3, 3], mean, atol=1e-5)
    np.testing.assert_allclose(ins.T_world_query, ins.traj @ ins.T_ee_query, atol=1e-12)
    np.testing.assert_allclose(
        ins.T_ee_query, invert_pose(demo.steps.T_world_ee[ins_seg.grasp_row - 1]) @ ins.T_world_query0
    )
    zq = descriptor(small_model, np.array(demo.clouds["mug"].points), ins.T_world_query0, ins.query_points_q)
    np.testing.assert_allclose(ins.z_q, zq, atol=1e-6)
    with pytest.raises(InvalidInputError):
        Constraint(("a", "b"), np.zeros(3), "mug").distance(Constraint(("a", "b"), np.zeros(3), "bin"))


def test_missing_weights_name_the_available_categories(tmp_path):
    demo_dir = tmp_path / "dom" / "demos"
    _copy_demo("mug_rim_bin", demo_dir)
    no_weights = tmp_path / "weights"
    no_weights.mkdir()
    with pytest.raises(
        UnknownNameError, match=r"NDF category with trained weights.*'(bin|mug)'.*valid choices"
    ):
        SkillLibrary.from_domain(tmp_path / "dom", model_provider=lambda c: load_model(c, no_weights))
    lib = SkillLibrary.from_domain(
        tmp_path / "dom", model_provider=lambda c: load_model(c, no_weights), strict=False
    )
    assert len(lib) == 0 and "mug_rim_bin" in lib.skipped


def test_library_cache_is_reused_and_invalidated(tmp_path, small_model):
    dom = tmp_path / "dom"
    _copy_demo("mug_rim_bin", dom / "demos")
    _copy_demo("tool_hang", dom / "demos")
    cache = dom / ".cache" / "skills"

    def provider(c):
        return small_model

    lib = SkillLibrary.from_domain(dom, model_provider=provider)
    assert lib.stats == {"hits": 0, "misses": 2}
    by_name = lib.skills_by_name()
    assert {k: [s.label for s in v] for k, v in by_name.items()} == {
        "pick": ["mug_rim_pick", "tool_pick"],
        "place": ["mug_bin_place"],
        "hang": ["tool_hang"],
    }
    assert (cache / ".gitignore").read_text().strip().endswith("*")
    assert len(list(cache.glob("*.npz"))) == 2

    again = SkillLibrary.from_domain(dom, model_provider=provider)
    assert again.stats == {"hits": 2, "misses": 0}
    for a, b in zip(lib, again, strict=True):
        assert a.label == b.label
        np.testing.assert_array_equal(a.features, b.features)
        if a.z_q is not None:
            np.testing.assert_array_equal(a.z_q, b.z_q)
            np.testing.assert_array_equal(a.T_ee_query, b.T_ee_query)

    # A changed demo file recomputes that demo only and replaces its cache entry.
    js = dom / "demos" / "mug_rim_bin.json"
    js.write_text(js.read_text().replace('"noise_scale": 1.0', '"noise_scale": 1.01'))
    changed = SkillLibrary.from_domain(dom, model_provider=provider)
    assert changed.stats == {"hits": 1, "misses": 1}
    assert len(list(cache.glob("mug_rim_bin.*.npz"))) == 1

    # New weights for a category recompute the demos that use it.
    torch.manual_seed(1)
    other = NDFModel(small_model.cfg).eval()
    retrained = SkillLibrary.from_domain(dom, model_provider=lambda c: other if c == "mug" else small_model)
    assert retrained.stats == {"hits": 1, "misses": 1}

    # Other extraction settings are other features.
    longer = SkillLibrary.from_domain(dom, model_provider=provider, config=SkillConfig(horizon=30))
    assert longer.stats == {"hits": 0, "misses": 2} and len(longer.skill("tool_pick").traj) == 30
    assert len(longer.skill("tool_hang").traj) == 150  # its demo label sets its own horizon

    # add_demo extends a library; re-adding replaces, does not duplicate.
    lib2 = SkillLibrary(model_provider=provider, cache_dir=cache)
    lib2.add_demo(_copy_demo("mug_handle_cabinet", tmp_path / "extra"))
    lib2.add_demo(tmp_path / "extra" / "mug_handle_cabinet.json")
    assert [s.label for s in lib2] == ["mug_handle_pick", "mug_cabinet_insert"]
    assert lib2.skill("mug_cabinet_insert").name == "insert"
    with pytest.raises(UnknownNameError):
        lib2.skill("nope")


# ----------------------------------------------------------------------------------------------- adaptation


def test_adaptation_mechanics(demos, small_model):
    demo = demos["mug_handle_cabinet"]
    pick, ins = (extract_skill(demo, s, lambda c: small_model) for s in segment_demo(demo))
    clouds = {"mug_1": demo.clouds["mug"], "cab": demo.clouds["cabinet"].points}
    kw = dict(
        model_provider=lambda c: small_model, settings=AdaptSettings(n_starts=2, iters=4, refine_iters=2)
    )
    with pytest.raises(AdaptationError, match="adapt its pick first"):
        adapt_skill(ins, clouds, {"mug": "mug_1", "cabinet": "cab"}, **kw)
    with pytest.raises(UnknownNameError):
        adapt_skill(pick, clouds, {"cup": "mug_1"}, **kw)
    with pytest.raises(UnknownNameError):
        adapt_skill(pick, clouds, None, **kw)  # no observed object named "mug"
    a_pick, a_ins = adapt_sequence(
        [(pick, {"mug": "mug_1"}), (ins, {"mug": "mug_1", "cabinet": "cab"})], clouds, **kw
    )
    assert a_pick.T_world_ee.shape == (20, 4, 4) and a_pick.losses.shape == (20,)
    assert set(a_pick.constraints) == {("mug_1", GRIPPER)}
    T_obj_ee = a_pick.constraints[("mug_1", GRIPPER)]
    np.testing.assert_allclose(
        T_obj_ee[:3, 3], a_pick.T_world_grasp[:3, 3] - demo.clouds["mug"].points.astype(float).mean(0)
    )
    assert a_ins.constraints == {}
    # TCP = query frame composed with the held-object constraint.
    np.testing.assert_allclose(a_ins.T_world_ee @ a_ins.T_ee_query, a_ins.T_world_query, atol=1e-9)
    mug_ref = make_pose(None, demo.clouds["mug"].points.astype(float).mean(0))
    np.testing.assert_allclose(
        T_obj_ee @ a_ins.T_ee_query, invert_pose(mug_ref) @ a_ins.T_world_query0, atol=1e-9
    )
    seq = adapt_skill(
        pick,
        clouds,
        {"mug": "mug_1"},
        model_provider=kw["model_provider"],
        settings=AdaptSettings(mode="sequential", n_starts=2, iters=4, refine_iters=2),
    )
    assert seq.mode == "sequential" and seq.T_world_ee.shape == (20, 4, 4)
    # Rigid approach (default): the pick's poses are the demo's moved rigidly onto the adapted grasp;
    # without it each pose is the field's own.
    for a in (a_pick, seq):
        np.testing.assert_allclose(
            invert_pose(a.T_world_grasp) @ a.T_world_ee, invert_pose(pick.traj[-1]) @ pick.traj, atol=1e-9
        )
    squashed = {"mug_1": demo.clouds["mug"].points.astype(float) * np.array([1.3, 0.8, 1.1])}
    free = adapt_skill(pick, squashed, {"mug": "mug_1"}, model_provider=kw["model_provider"],
                       settings=AdaptSettings(n_starts=2, iters=4, refine_iters=10, rigid_approach=False,
                                              registration_fallback=False))
    assert not np.allclose(
        invert_pose(free.T_world_grasp) @ free.T_world_ee, invert_pose(pick.traj[-1]) @ pick.traj, atol=1e-4
    )
    with pytest.raises(UnknownNameError):
        AdaptSettings(mode="parallel")
    with pytest.raises(UnknownNameError, match="xyz_yaw"):
        AdaptSettings(dof="full")
    with pytest.raises(InvalidInputError):
        AdaptSettings(tilt_weight=-1.0)


@pytest.mark.parametrize("mode", ["batched", "sequential"])
def test_upright_prior_keeps_the_demo_tilt(demos, small_model, mode):
    """dof="xyz_yaw" (default): every adapted pose is a demo pose turned about world z and moved."""
    demo = demos["mug_handle_cabinet"]
    pick, ins = (extract_skill(demo, s, lambda c: small_model) for s in segment_demo(demo))
    A = make_pose(rot_z(1.3), np.array([0.05, 0.1, 0.0]))
    clouds = _moved_clouds(demo, A)
    st = AdaptSettings(mode=mode, n_starts=3, iters=6, refine_iters=4)
    assert st.dof == "xyz_yaw"
    a_pick, a_ins = adapt_sequence([(pick, None), (ins, None)], clouds, model_provider=lambda c: small_model,
                                   settings=st)
    up = np.array([0.0, 0.0, 1.0])

    def tilt(T: np.ndarray) -> np.ndarray:
        return np.einsum("...ji,j->...i", T[..., :3, :3], up)

    np.testing.assert_allclose(tilt(a_pick.T_world_ee), tilt(pick.traj), atol=1e-4)
    np.testing.assert_allclose(tilt(a_ins.T_world_query), tilt(ins.T_world_query), atol=1e-4)
    np.testing.assert_allclose(tilt(a_ins.T_world_query0), tilt(ins.T_world_query0), atol=1e-4)
    se3 = adapt_skill(pick, clouds, model_provider=lambda c: small_model,
                      settings=AdaptSettings(mode=mode, n_starts=3, iters=6, refine_iters=4, dof="se3",
                                             registration_fallback=False))  # the field's own answer
    assert not np.allclose(tilt(se3.T_world_ee), tilt(pick.traj), atol=1e-3)


def test_skills_code_reads_no_ground_truth():
    """Planner-facing skill code uses clouds and robot state only (no object poses, meshes, frames)."""
    root = Path(__file__).resolve().parents[1] / "nodtamp" / "skills"
    banned = re.compile(r"\.(T_world_obj|held_object|scene|instance|frame\(|get_pose|object_poses)\b")
    for f in ("segmentation.py", "skill.py", "adaptation.py", "library.py"):
        hits = banned.findall((root / f).read_text())
        assert not hits, (f, hits)


# ----------------------------------------------------------------------------------------------- trained NDFs


def _require_weights(*categories: str) -> None:
    for c in categories:
        if not (WEIGHTS_DIR / f"{c}.pt").exists():
            pytest.skip(
                f"trained NDF weights {WEIGHTS_DIR / (c + '.pt')} are absent (train with nodtamp train-ndf)"
            )


def _rigid_errors(adapted: np.ndarray, expected: np.ndarray) -> tuple[float, float]:
    dt, dr = pose_distance(adapted, expected)
    return float(np.max(dt)) * 1000, float(np.degrees(np.max(dr)))


@pytest.mark.parametrize("name", ["mug_handle_cabinet", "mug_rim_bin"])
def test_rigid_copy_gives_back_the_moved_pick(demos, name):
    _require_weights("mug")
    demo = demos[name]
    pick = extract_skill(demo, segment_demo(demo)[0], load_model)
    a = adapt_skill(pick, _moved_clouds(demo, A_RIGID), settings=AdaptSettings(n_starts=16, iters=200))
    mm, deg = _rigid_errors(a.T_world_ee, A_RIGID @ pick.traj)
    assert mm <= 5.0 and deg <= 5.0, (mm, deg)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["batched", "sequential"])
def test_rigid_copy_gives_back_the_moved_insert(demos, mode):
    _require_weights("mug", "cabinet")
    demo = demos["mug_handle_cabinet"]
    skills = [extract_skill(demo, s, load_model) for s in segment_demo(demo)]
    out = adapt_sequence(
        [(s, None) for s in skills], _moved_clouds(demo, A_RIGID), settings=AdaptSettings(mode=mode)
    )
    for a, s in zip(out, skills, strict=True):
        mm, deg = _rigid_errors(a.T_world_ee, A_RIGID @ s.traj)
        assert mm <= 5.0 and deg <= 5.0, (s.label, mm, deg)


def test_contact_shift_recentres_the_points_between_the_fingers():
    """A grasp moved 2 cm across its closing axis off a wall is moved back; a matching one stays."""
    from nodtamp.skills.adaptation import contact_shift

    rng = np.random.default_rng(0)
    # A wall in the TCP frame of the demo grasp: x along the pads, y across (closing), z the approach.
    wall = np.c_[rng.uniform(-0.03, 0.03, 800), rng.uniform(-0.003, 0.003, 800), rng.uniform(-0.03, 0.03, 800)]
    T_demo = np.eye(4)
    same = contact_shift(T_demo, wall, T_demo, wall)
    assert same is None or np.allclose(same, 0, atol=1e-3)
    T_off = np.eye(4)
    T_off[:3, 3] = (0.0, 0.02, 0.0)
    shift = contact_shift(T_demo, wall, T_off, wall)
    assert shift is not None and np.allclose(shift, (0.0, -0.02, 0.0), atol=2e-3)
    # Nothing between the fingers: no shift.
    far = np.eye(4)
    far[:3, 3] = (0.0, 0.0, 0.3)
    assert contact_shift(T_demo, wall, far, wall) is None


def _pick_scene(demo_file: str, problem_file: str, seed: int, name: str):
    """The first skill of ``demo_file``, the segmented clouds of ``problem_file``'s scene at ``seed``, and
    the ground-truth pose (4, 4) and instance of its object ``name``."""
    import nodtamp
    from nodtamp.perception import segment_point_clouds

    demo = read_demo(DEMO_DIR / demo_file)
    pick = extract_skill(demo, segment_demo(demo)[0], load_model)
    problem = nodtamp.load_problem(Path(__file__).resolve().parents[1] / "problems" / problem_file)
    backend = problem.make_backend(seed)
    try:
        clouds = segment_point_clouds(backend.observe(), 2000, rng=np.random.default_rng(seed))
        return pick, clouds, backend.world.get_pose(name), backend.world.object(name).instance
    finally:
        backend.close()


def test_grasp_mismatch_tells_a_grasp_across_a_wall_from_one_along_it():
    """The demo's pads closed across a wall: the same grasp scores near 0, one turned a quarter turn about
    its approach axis (the pads sliding along the wall) and one closing on air score far worse."""
    from nodtamp.skills.adaptation import GRASP_MISMATCH_OK_M, grasp_mismatch

    rng = np.random.default_rng(0)
    wall = np.c_[rng.uniform(-0.03, 0.03, 800), rng.uniform(-0.003, 0.003, 800), rng.uniform(-0.03, 0.03, 800)]
    other = wall + rng.normal(0.0, 0.0005, wall.shape)  # another sample of the same wall
    T = np.eye(4)
    along = make_pose(rot_z(np.pi / 2)[:3, :3], np.zeros(3))
    air = make_pose(np.eye(3), (0.0, 0.0, 0.3))
    assert grasp_mismatch(T, wall, T, other) < GRASP_MISMATCH_OK_M  # sparse samples: not 0
    assert grasp_mismatch(T, wall, along, other) > 0.004
    assert grasp_mismatch(T, wall, air, other) == pytest.approx(0.01)


def test_a_rim_grasp_turned_along_the_wall_loses_to_the_registered_demo_grasp():
    """TableClear seed 5, mug_0: the mug field puts the rim grasp a quarter turn round the rim from where
    its heading fits (closing axis 50 deg off the wall's normal: the fingers would slide along the wall).
    With the grasp check the registered demo grasp wins and closes across the wall."""
    _require_weights("mug")
    pick, clouds, T_world_mug, _ = _pick_scene("mug_rim_bin.npz", "table_clear.pddl", 5, "mug_0")

    def off_normal_deg(T_world_ee: np.ndarray) -> float:
        """Angle between the closing axis and the wall's normal (the radial direction) at the grasp."""
        T = invert_pose(T_world_mug) @ T_world_ee
        radial = T[:2, 3] / np.linalg.norm(T[:2, 3])
        closing = T[:2, 1] / np.linalg.norm(T[:2, 1])
        return float(np.degrees(np.arccos(min(1.0, abs(float(radial @ closing))))))

    angles = {}
    for on in (True, False):
        a = adapt_skill(pick, clouds, {"mug": "mug_0"}, settings=AdaptSettings(n_starts=8, iters=80,
                                                                                seed=5,
                                                                                registration_fallback=on))
        angles[on] = off_normal_deg(a.T_world_ee[-1])
        assert ("grasp_registration" in a.meta) is on, a.meta
    assert angles[True] < 25.0 and angles[False] > 40.0, angles


def test_local_correction_registers_the_meeting_region_and_refuses_large_jumps():
    """A post (the target) observed where the field put it 8 mm and 10 deg off: the correction moves the
    pose back; an answer 10 cm off is not a refinement and gets None."""
    from nodtamp.geometry import make_pose, transform_points
    from nodtamp.skills.adaptation import local_correction

    rng = np.random.default_rng(0)
    # An upright square post 4 cm wide, 10 cm tall, seen on its top and two sides.
    top = np.c_[rng.uniform(-0.02, 0.02, 600), rng.uniform(-0.02, 0.02, 600), np.full(600, 0.1)]
    side_x = np.c_[np.full(400, 0.02), rng.uniform(-0.02, 0.02, 400), rng.uniform(0.0, 0.1, 400)]
    side_y = np.c_[rng.uniform(-0.02, 0.02, 400), np.full(400, -0.02), rng.uniform(0.0, 0.1, 400)]
    demo = np.concatenate([top, side_x, side_y])
    region = demo[demo[:, 2] > 0.06]
    T_demo = make_pose(None, [0.0, 0.0, 0.12])  # the key pose above the post in the demo
    a = np.radians(10.0)
    R = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])
    T_true = make_pose(R, [0.5, 0.1, 0.0])  # where the post is now
    observed = transform_points(T_true, demo)
    T_ndf = make_pose(None, [0.5 + 0.008, 0.1, 0.0]) @ T_demo  # the field's answer: no turn, 8 mm off
    C = local_correction(demo, region, T_demo, T_ndf, observed)
    assert C is not None
    fixed = C @ T_ndf
    want = T_true @ T_demo
    assert np.linalg.norm(fixed[:3, 3] - want[:3, 3]) < 0.002
    assert np.degrees(np.arccos(np.clip((np.trace(fixed[:3, :3].T @ want[:3, :3]) - 1) / 2, -1, 1))) < 1.5
    far = make_pose(None, [0.6, 0.1, 0.0]) @ T_demo
    assert local_correction(demo, region, T_demo, far, observed) is None


def _box_floor_and_cup(rng, floor_z, cup_bottom_z, cup_xy=(0.0, 0.0)):
    """A container's floor (a 16 x 16 cm plate at ``floor_z``) with one wall 9 cm from the cup's axis, and an
    upright cup (radius 4 cm, height 8 cm; side and rim) standing at ``cup_bottom_z``: (target, held)."""
    floor = np.c_[rng.uniform(-0.08, 0.08, 800), rng.uniform(-0.08, 0.08, 800), np.full(800, floor_z)]
    wall = np.c_[np.full(300, 0.09), rng.uniform(-0.08, 0.08, 300), rng.uniform(0.0, 0.1, 300)]
    a = rng.uniform(0.0, 2 * np.pi, 600)
    cup = np.c_[0.04 * np.cos(a), 0.04 * np.sin(a), rng.uniform(0.0, 0.08, 600)]
    cup[:, :2] += cup_xy
    cup[:, 2] += cup_bottom_z
    return np.concatenate([floor, wall]), cup


def test_support_correction_sets_a_placement_as_high_above_the_floor_as_the_demo():
    """The demo let a cup go 4 mm above a container's floor; another container (floor 5 mm lower), where
    the placement would let the cup go 14 mm above its floor, is corrected by -10 mm. A demo that dropped
    the cup from 5 cm, or a container with no floor under the cup, is left alone."""
    from nodtamp.skills.adaptation import support_correction, support_height

    rng = np.random.default_rng(0)
    demo_t, demo_h = _box_floor_and_cup(rng, 0.012, 0.0)  # the cup on the table before the pick
    new_t, new_h = _box_floor_and_cup(rng, 0.007, 0.0, cup_xy=(0.3, 0.1))
    T_demo = make_pose(None, [0.0, 0.0, 0.016])  # the demo released it 4 mm above its floor
    T_new = make_pose(rot_z(0.5), [0.0, 0.0, 0.021]) @ make_pose(None, [-0.3, -0.1, 0.0])
    surface, bottom = support_height(demo_t, demo_h + [0.0, 0.0, 0.016])
    assert surface == pytest.approx(0.012, abs=1e-3) and bottom == pytest.approx(0.016, abs=1e-3)
    dz = support_correction(demo_h, demo_t, T_demo, new_h, new_t, T_new)
    assert dz == pytest.approx(-0.010, abs=1.5e-3)
    dropped = make_pose(None, [0.0, 0.0, 0.062])
    assert support_correction(demo_h, demo_t, dropped, new_h, new_t, T_new) is None
    no_floor = new_t[new_t[:, 0] > 0.085]  # only the wall seen
    assert support_correction(demo_h, demo_t, T_demo, new_h, no_floor, T_new) is None


def _turn_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def _heading_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))


def test_target_heading_takes_the_targets_heading_and_breaks_symmetry_ties_by_the_demos():
    """A key pose on a target whose heading the field got 40 deg wrong: a square stand (four equally good
    headings) turned 25 deg gives back the pose turned with the stand, not one of its other sides; a round
    post (every heading alike) keeps the demo's heading in the world."""
    from nodtamp.geometry import make_pose, transform_points
    from nodtamp.skills.adaptation import target_heading

    rng = np.random.default_rng(1)

    def stand(n: int = 1) -> np.ndarray:
        """A square plate 14 cm wide, 1.5 cm thick, seen on its top and two sides, with a 4 cm post on
        it; every call samples new points (a camera never sees the same points twice)."""
        plate = np.c_[rng.uniform(-0.07, 0.07, (900, 2)), np.full(900, 0.015)]
        side_x = np.c_[np.full(300, 0.07), rng.uniform(-0.07, 0.07, 300), rng.uniform(0.0, 0.015, 300)]
        side_y = np.c_[rng.uniform(-0.07, 0.07, 300), np.full(300, -0.07), rng.uniform(0.0, 0.015, 300)]
        post = np.c_[rng.uniform(-0.02, 0.02, (300, 2)), np.full(300, 0.1)]
        post_x = np.c_[np.full(200, 0.02), rng.uniform(-0.02, 0.02, 200), rng.uniform(0.015, 0.1, 200)]
        return np.concatenate([plate, side_x, side_y, post, post_x])

    def round_post() -> np.ndarray:
        a, h = rng.uniform(0, 2 * np.pi, 1500), rng.uniform(0.0, 0.1, 1500)
        return np.c_[0.02 * np.cos(a), 0.02 * np.sin(a), h]

    T_demo = make_pose(_turn_z(-20.0), [0.03, 0.0, 0.15])  # the key pose in the demo (stand at the origin)
    T_true = make_pose(_turn_z(25.0), [0.55, 0.05, 0.0])  # where the stand is now
    want = T_true @ T_demo
    T_ndf = make_pose(_turn_z(40.0), [0.0, 0.0, 0.0])
    T_ndf[:3, 3] = want[:3, 3] - T_ndf[:3, :3] @ want[:3, 3] + np.array([0.004, -0.003, 0.0])
    T_ndf = T_ndf @ want  # the field's answer: 40 deg too far round, 5 mm off
    C = target_heading(stand(), T_demo, T_ndf, transform_points(T_true, stand()))
    assert C is not None
    err = _heading_deg((C @ T_ndf)[:3, :3] @ want[:3, :3].T)
    assert abs(err) < 3.0, err

    # A round post: no heading to register; the demo's world heading (-20 deg) is kept.
    C = target_heading(round_post(), T_demo, T_ndf, transform_points(T_true, round_post()))
    assert C is not None
    err = _heading_deg((C @ T_ndf)[:3, :3]) - _heading_deg(T_demo[:3, :3])
    assert abs(err) < 5.0, err  # the polish, free in heading, drifts a little where nothing holds it


def test_grasp_registration_finds_the_handle_of_another_mug_turned_and_moved():
    """A cylinder with a vertical bar for a handle, the demo grasp across the bar; another instance (wider,
    taller, the bar higher and farther out) turned 120 deg and moved: the search by what lies between
    the pads puts the grasp across the new bar, within 5 mm and 8 deg of the true one."""
    from nodtamp.geometry import make_pose, transform_points
    from nodtamp.skills.adaptation import grasp_registration

    def mug(seed: int, r: float, h: float, bar_x: float, bar_z: tuple[float, float]) -> np.ndarray:
        rng = np.random.default_rng(seed)
        phi = rng.uniform(-np.pi, np.pi, 2000)
        body = np.c_[r * np.cos(phi[:1700]), r * np.sin(phi[:1700]), rng.uniform(0.0, h, 1700)]
        bar = np.c_[bar_x + 0.005 * np.cos(phi[1700:]), 0.005 * np.sin(phi[1700:]), rng.uniform(*bar_z, 300)]
        return np.concatenate([body, bar]) + rng.normal(0.0, 0.0005, (2000, 3))

    # TCP: pad width along the bar (x = world z), approaching it from outside (z = -world x).
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    T_demo_ee = make_pose(R, [0.055, 0.0, 0.055])
    T_true = make_pose(_turn_z(120.0), [0.5, 0.2, 0.0])
    observed = transform_points(T_true, mug(1, 0.045, 0.11, 0.062, (0.04, 0.09)))
    T = grasp_registration(T_demo_ee, mug(0, 0.04, 0.1, 0.055, (0.03, 0.08)), observed)
    assert T is not None
    want = T_true @ make_pose(R, [0.062, 0.0, 0.065])
    local = invert_pose(want) @ T
    assert np.hypot(local[1, 3], local[2, 3]) < 0.005, local[:3, 3]  # across the bar; along it the grasp may slide
    assert abs(_heading_deg(T[:3, :3] @ want[:3, :3].T)) < 8.0


def test_target_registration_recovers_a_key_pose_on_a_thin_target_seen_from_one_side():
    """The fallback for a field that got the key pose wholly wrong: the demo's L-shaped frame (seen all
    round) registered onto a half-seen frame turned 130 deg gives the demo's key pose (at the arm's hook
    point) carried onto the new frame to within 6 mm and 3 deg."""
    from nodtamp.geometry import make_pose, transform_points
    from nodtamp.skills.adaptation import target_registration

    def frame(seed: int, half: bool) -> np.ndarray:
        rng = np.random.default_rng(seed)
        phi = rng.uniform(-np.pi, 0.0, 2000) if half else rng.uniform(-np.pi, np.pi, 2000)
        peg = np.c_[0.007 * np.cos(phi[:1400]), 0.007 * np.sin(phi[:1400]), rng.uniform(0.0, 0.2, 1400)]
        arm = np.c_[rng.uniform(0.0, 0.1, 600), 0.0055 * np.sin(phi[1400:]), 0.2 + 0.0055 * np.cos(phi[1400:])]
        return np.concatenate([peg, arm])

    T_demo = make_pose(_turn_z(90.0), [0.07, 0.0, 0.19])  # the ring's query frame at the hook in the demo
    T_true = make_pose(_turn_z(130.0), [0.6, -0.1, 0.03])
    T_key = target_registration(frame(0, False), T_demo, transform_points(T_true, frame(1, True)))
    assert T_key is not None
    want = T_true @ T_demo
    assert np.linalg.norm(T_key[:3, 3] - want[:3, 3]) < 0.006
    assert abs(_heading_deg(T_key[:3, :3] @ want[:3, :3].T)) < 3.0


def test_library_cache_survives_concurrent_writers(tmp_path, small_model):
    """Trial workers build the same library at once: simultaneous cache writes must not collide."""
    from concurrent.futures import ThreadPoolExecutor

    dom = tmp_path / "dom"
    _copy_demo("mug_rim_bin", dom / "demos")
    lib = SkillLibrary.from_domain(dom, model_provider=lambda c: small_model)
    (entry,) = (dom / ".cache" / "skills").glob("mug_rim_bin.*.npz")
    key = entry.name.split(".")[1]
    arrays = [{"x": np.arange(1000.0)}]
    with ThreadPoolExecutor(8) as pool:
        list(pool.map(lambda _: lib._write_cache("mug_rim_bin", key, arrays), range(32)))
    assert [p.name for p in entry.parent.glob("mug_rim_bin.*")] == [entry.name]  # no temporaries left
    np.testing.assert_array_equal(np.load(entry)["0/x"], np.arange(1000.0))


def test_a_grasp_the_field_puts_beside_the_object_falls_back_to_the_registered_demo_grasp():
    """ToolHang seed 8, the tool lying flat as the cameras see it: the tool field's grasp lands beside the
    handle bar (nothing between the pads, 54 mm / 150 deg off the ground-truth handle grasp); the fallback
    takes the demo grasp on the registered tool cloud, within 15 mm (along the bar, where the grasp may
    slide) and 5 deg."""
    _require_weights("tool")
    from nodtamp.tasks.tool_hang import tool_grasp_tcp

    pick, clouds, T_world_tool, tool = _pick_scene("tool_hang.npz", "tool_hang.pddl", 8, "tool")
    want = T_world_tool @ tool_grasp_tcp(tool)
    errors = {}
    for on in (True, False):
        a = adapt_skill(pick, clouds, settings=AdaptSettings(registration_fallback=on))
        assert ("grasp_registration" in a.meta) is on
        dt, dr = pose_distance(a.T_world_ee[-1], want)
        # A parallel-jaw grasp turned half a turn about its approach axis is the same grasp.
        dr2 = pose_distance(a.T_world_ee[-1] @ np.diag([-1.0, -1.0, 1.0, 1.0]), want)[1]
        errors[on] = (float(dt) * 1000, float(np.degrees(min(dr, dr2))))
    assert errors[True][0] < 15.0 and errors[True][1] < 5.0, errors
    assert errors[False][0] > 30.0, errors


def test_a_held_frame_the_field_misplaces_is_placed_by_registering_the_demo_frame():
    """ToolHang seed 3: the frame field's query frame on the held frame ends at descriptor distance 0.89
    and beyond the local correction's reach, and the plan put the peg 70 mm from the stand's hole. With the
    registration fallback the demo's whole frame registered onto the observed one places it, and the peg's
    planned tip is within a few mm of the ground truth."""
    _require_weights("frame", "stand")
    import nodtamp
    from nodtamp.perception import segment_point_clouds
    from nodtamp.skills import adapt_sequence
    from nodtamp.solve import SolveSettings
    from nodtamp.tasks.tool_hang import frame_stand_pose

    problem = nodtamp.load_problem(Path(__file__).resolve().parents[1] / "problems" / "tool_hang.pddl")
    backend = problem.make_backend(3)
    try:  # the clouds as solve makes them
        clouds = segment_point_clouds(backend.observe(), SolveSettings().n_points, rng=np.random.default_rng(3))
        T_world_frame, T_world_stand = backend.world.get_pose("frame"), backend.world.get_pose("stand")
        frame, stand = backend.world.object("frame").instance, backend.world.object("stand").instance
    finally:
        backend.close()
    T_tip = frame_stand_pose(frame, stand, T_world_stand) @ frame.frame("peg_tip")
    skills = {s.label: s for s in SkillLibrary.from_domain(problem.domain_dir).skills}  # the skills solve uses
    pick, insert = skills["frame_pick"], skills["frame_stand_insert"]
    tips = {}
    for on in (True, False):
        settings = AdaptSettings(n_starts=8, iters=80, seed=3, registration_fallback=on)
        a_pick, a_ins = adapt_sequence([(pick, None), (insert, None)], clouds, settings=settings)
        assert ("held_registration" in a_ins.meta) is on, a_ins.meta
        T_plan = a_ins.T_world_ee[-1] @ invert_pose(a_pick.T_world_ee[-1]) @ T_world_frame
        tips[on] = 1000 * float(np.linalg.norm((T_plan @ frame.frame("peg_tip"))[:3, 3] - T_tip[:3, 3]))
    assert tips[True] < 6.0 and tips[False] > 30.0, tips
