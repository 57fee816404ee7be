"""Skills: segmentation of the shipped demos, bad demo files, skill records, the feature cache (adaptation:
test_adaptation.py, its corrections: test_corrections.py)."""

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
from nodtamp.geometry import invert_pose
from nodtamp.ndf import NDFModel, descriptor, gripper_query_points, load_model
from nodtamp.skills import (
    GRIPPER,
    HAND_OBJECT,
    OBJECT_OBJECT,
    Constraint,
    Skill,
    SkillConfig,
    SkillLibrary,
    extract_skill,
    read_demo,
    segment_demo,
)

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


@pytest.fixture(scope="module")
def demos():
    return {name: read_demo(DEMO_DIR / f"{name}.npz") for name in EXPECTED}


def _copy_demo(name: str, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    for ext in (".npz", ".json"):
        shutil.copy(DEMO_DIR / f"{name}{ext}", out / f"{name}{ext}")
    return out / f"{name}.npz"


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


def test_skill_types_come_from_the_labels_not_a_fixed_list(demos):
    """Any word may be a skill type (symbolic.json relates it to a predicate): the label's last word, or
    its explicit ``type``; unlabelled segments fall back to the target's category."""
    demo = demos["mug_rim_bin"]

    def relabel(second):
        return dataclasses.replace(demo, skills=(demo.skills[0], {**demo.skills[1], **second}))

    assert segment_demo(relabel({"name": "mug_bin_stack"}))[1].name == "stack"
    assert segment_demo(relabel({"name": "mug_2", "type": "drop"}))[1].name == "drop"
    assert segment_demo(relabel({"name": "mug_bin_place_2"}))[1].name == "place"  # numbers are not words
    with pytest.raises(DemoFormatError, match=r"skills\[1\]\.type is 'two words'"):
        segment_demo(relabel({"type": "two words"}))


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


# ----------------------------------------------------------------------------------------------- ground truth


def test_skills_code_reads_no_ground_truth():
    """Planner-facing skill code uses clouds and robot state only (no object poses, meshes, frames)."""
    root = Path(__file__).resolve().parents[1] / "nodtamp" / "skills"
    banned = re.compile(r"\.(T_world_obj|held_object|scene|instance|frame\(|get_pose|object_poses)\b")
    for f in ("segmentation.py", "skill.py", "adaptation.py", "library.py"):
        hits = banned.findall((root / f).read_text())
        assert not hits, (f, hits)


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

