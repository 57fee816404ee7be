"""Corrections outside the paper: the settings record, what each step records, each flag switching its
step off, and the geometric steps themselves (grasp check, contact shift, local registration, target
heading and registration, support correction) on synthetic and observed clouds."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

import nodtamp
from nodtamp.errors import InvalidInputError
from nodtamp.geometry import invert_pose, make_pose, pose_distance, rot_z, transform_points
from nodtamp.ndf import WEIGHTS_DIR, load_model
from nodtamp.perception import PointCloud, segment_point_clouds
from nodtamp.skills import (
    AdaptSettings,
    Correction,
    Corrections,
    CorrectionUse,
    SkillLibrary,
    adapt_sequence,
    adapt_skill,
    extract_skill,
    read_demo,
    segment_demo,
)
from nodtamp.skills.corrections import CorrectionLog
from nodtamp.skills.grasp_correction import contact_shift, grasp_mismatch, grasp_registration
from nodtamp.skills.local_registration import local_correction, target_heading, target_registration
from nodtamp.skills.placement_correction import support_correction, support_height, tight_placement
from nodtamp.tasks.spec import make_backend

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]
TABLETOP_DEMOS = ROOT / "domains" / "tabletop" / "demos"
DEMO_DIR = ROOT / "domains" / "tabletop" / "demos"
# The meta keys each correction writes when it is taken (or, for the grasp check, when it fired).
META_KEYS = {
    Correction.CONTACT_SHIFT: ("contact_shift_m",),
    Correction.GRASP_CHECK: ("grasp_mismatch_m", "grasp_registration"),
    Correction.LOCAL_REFINEMENT: ("held_correction", "target_correction"),
    Correction.HELD_REGISTRATION: ("held_registration",),
    Correction.TARGET_HEADING: ("target_heading",),
    Correction.TARGET_REGISTRATION: ("target_registration",),
    Correction.SUPPORT_CORRECTION: ("support_shift_m",),
}


def _require_weights(*categories: str) -> None:
    for c in categories:
        if not (WEIGHTS_DIR / f"{c}.pt").exists():
            pytest.skip(
                f"trained NDF weights {WEIGHTS_DIR / (c + '.pt')} are absent (train with nodtamp train-ndf)"
            )


# ----------------------------------------------------------------------------------------------- the record


def test_the_settings_record_has_one_flag_per_correction_and_checks_its_constants():
    on, off = Corrections(), Corrections.off()
    assert all(on.enabled(c) for c in Correction) and not any(off.enabled(c) for c in Correction)
    assert {c.value for c in Correction} == {
        "grasp_check", "contact_shift", "rigid_approach", "local_refinement", "target_heading",
        "target_registration", "held_registration", "support_correction", "upright_prior", "next_minimum",
        "turn_lookahead", "in_hand_registration", "placed_target_registration",
    }
    assert (on.dof, off.dof) == ("xyz_yaw", "se3")
    assert off.local_radius_m == on.local_radius_m  # off() switches the steps, not their constants
    assert Corrections.off(touch_min_points=30).touch_min_points == 30
    assert AdaptSettings().corrections == on
    assert AdaptSettings(corrections=off).corrections.upright_prior is False
    with pytest.raises(InvalidInputError):
        Corrections(grasp_check="yes")
    with pytest.raises(InvalidInputError):
        Corrections(local_radius_m=-0.01)
    with pytest.raises(InvalidInputError):
        Corrections(held_turns_deg=(0.0, float("nan")))
    with pytest.raises(TypeError):
        Corrections(registration_fallback=False)  # split into grasp_check / held_ / target_registration


def test_the_log_records_enabled_corrections_in_order_and_summarises_them_as_json():
    log = CorrectionLog(Corrections(target_heading=False))
    log.fired(Correction.GRASP_CHECK, field_mismatch_m=0.007)
    log.taken(Correction.CONTACT_SHIFT, shift_m=0.004)
    uses = log.uses()
    assert [u.name for u in uses] == [c for c in Correction if c is not Correction.TARGET_HEADING]
    by = {u.name: u for u in uses}
    assert by[Correction.GRASP_CHECK] == CorrectionUse(Correction.GRASP_CHECK, True, False, {"field_mismatch_m": 0.007})
    assert by[Correction.CONTACT_SHIFT].fired and by[Correction.CONTACT_SHIFT].taken  # taken implies fired
    assert not by[Correction.SUPPORT_CORRECTION].fired
    assert CorrectionLog(Corrections.off()).uses() == ()


# ----------------------------------------------------------------------------------------------- the flags


@pytest.fixture(scope="module")
def small_scene(small_model):
    """The mug-into-cabinet demo's skills on an untrained field, the demo scene turned and moved."""
    demo = read_demo(DEMO_DIR / "mug_handle_cabinet.npz")
    skills = [extract_skill(demo, s, lambda c: small_model) for s in segment_demo(demo)]
    A = make_pose(rot_z(1.3), np.array([0.05, 0.1, 0.0]))
    clouds = {n: PointCloud(n, c.category, c.points @ A[:3, :3].T + A[:3, 3]) for n, c in demo.clouds.items()}

    def adapt(corrections: Corrections = Corrections(), mode: str = "batched"):  # noqa: B008 (frozen)
        st = AdaptSettings(mode=mode, n_starts=3, iters=6, refine_iters=4, corrections=corrections)
        return adapt_sequence([(s, None) for s in skills], clouds, model_provider=lambda c: small_model, settings=st)

    return skills, adapt


# T_world_ee[-1] of the pick and the insert on small_scene, batched, with the default corrections, as
# adapt_skill gave them before the corrections moved out of adaptation.py (the same seed, same poses), to
# 1e-4: the encoder's channel mixing as one matrix product (VNLinear) rounds float32 sums in another
# order, which moved them by 2e-5.
BEFORE = {
    "pick": [
        [0.5567020021142541, 0.14740717021178665, 0.8175292086599315, 0.15145404585981478],
        [0.08241160718136165, -0.9890756708019123, 0.12221965647771703, 0.47538288272241114],
        [0.8266143041611159, -0.0006660314554899374, -0.5627684679851335, 0.058124990199041916],
        [0.0, 0.0, 0.0, 1.0],
    ],
    "insert": [
        [0.32141179719587754, 0.8284503691619227, 0.45865503644764466, -0.0038272184731872397],
        [0.45650355607826715, -0.5599147792243551, 0.6914477155172593, 0.6593072607104984],
        [0.8296378486491638, -0.012861797759829397, -0.558153755023804, 0.07261874645144942],
        [0.0, 0.0, 0.0, 1.0],
    ],
}


def test_default_corrections_give_the_poses_of_before(small_scene):
    _, adapt = small_scene
    pick, ins = adapt()
    np.testing.assert_allclose(pick.T_world_ee[-1], BEFORE["pick"], atol=1e-4)
    np.testing.assert_allclose(ins.T_world_ee[-1], BEFORE["insert"], atol=1e-4)
    used = pick.corrections_summary()
    assert json.loads(json.dumps(used)) == used
    assert used["upright_prior"] == used["rigid_approach"] == {"fired": True, "taken": True}
    assert used["contact_shift"] == {"fired": True, "taken": "contact_shift_m" in pick.meta}
    assert not any(used[c]["fired"] for c in ("held_registration", "target_heading", "support_correction"))
    assert set(used) == {c.value for c in Correction}  # every enabled correction, fired or not
    used = ins.corrections_summary()
    assert used["support_correction"] == {"fired": True, "taken": "support_shift_m" in ins.meta}
    assert not used["grasp_check"]["fired"] and not used["rigid_approach"]["fired"]  # pick-only steps


@pytest.mark.parametrize("mode", ["batched", "sequential"])
def test_the_paper_method_takes_no_correction(small_scene, mode):
    skills, adapt = small_scene
    for a in adapt(Corrections.off(), mode):
        assert a.corrections_used == () and a.corrections_summary() == {}
        assert all(not u.taken for u in a.corrections_used)
        assert a.meta == {}
    pick, _ = adapt(Corrections.off(), mode)
    on, _ = adapt(Corrections(), mode)
    # No rigid approach: the poses are the field's own, not the demo's moved onto the grasp.
    assert not np.allclose(invert_pose(pick.T_world_ee[-1]) @ pick.T_world_ee,
                           invert_pose(skills[0].traj[-1]) @ skills[0].traj, atol=1e-4)
    np.testing.assert_allclose(invert_pose(on.T_world_ee[-1]) @ on.T_world_ee,
                               invert_pose(skills[0].traj[-1]) @ skills[0].traj, atol=1e-9)


@pytest.mark.parametrize("name", list(Correction))
def test_a_correction_switched_off_never_fires(small_scene, name):
    _, adapt = small_scene
    for a in adapt(Corrections(**{name.value: False})):
        used = a.corrections_summary()
        assert name.value not in used, used
        assert not set(META_KEYS.get(name, ())) & set(a.meta), a.meta
    # Switched on alone it may fire; nothing else does.
    for a in adapt(Corrections(**{**{c.value: False for c in Correction}, name.value: True})):
        assert set(a.corrections_summary()) == {name.value}
        assert set(a.meta) <= set(META_KEYS.get(name, ())), a.meta


def test_skills_correction_code_reads_no_ground_truth():
    """The corrections use clouds and robot state only (no object poses, meshes, frames)."""
    root = ROOT / "nodtamp" / "skills"
    banned = re.compile(r"\.(T_world_obj|held_object|scene|instance|frame\(|get_pose|object_poses)\b")
    for f in ("corrections.py", "grasp_correction.py", "local_registration.py", "placement_correction.py"):
        hits = banned.findall((root / f).read_text())
        assert not hits, (f, hits)


# ----------------------------------------------------------------------------------------------- the steps


def test_contact_shift_recentres_the_points_between_the_fingers():
    """A grasp moved 2 cm across its closing axis off a wall is moved back; a matching one stays."""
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


def _pick_scene(demo_file: str, problem_file: str, seed: int, name: str, provider=load_model):
    """The first skill of ``demo_file`` (its features from ``provider``'s fields), the segmented clouds of
    ``problem_file``'s scene at ``seed``, and the ground-truth pose (4, 4) and instance of its object ``name``."""
    demo = read_demo(DEMO_DIR / demo_file)
    pick = extract_skill(demo, segment_demo(demo)[0], provider)
    problem = nodtamp.load_problem(ROOT / "problems" / problem_file)
    backend = make_backend(problem, seed)
    try:
        clouds = segment_point_clouds(backend.observe(), 2000, rng=np.random.default_rng(seed))
        return pick, clouds, backend.world.get_pose(name), backend.world.object(name).instance
    finally:
        backend.close()


def test_grasp_mismatch_tells_a_grasp_across_a_wall_from_one_along_it():
    """The demo's pads closed across a wall: the same grasp scores near 0, one turned a quarter turn about
    its approach axis (the pads sliding along the wall) and one closing on air score far worse."""
    rng = np.random.default_rng(0)
    wall = np.c_[rng.uniform(-0.03, 0.03, 800), rng.uniform(-0.003, 0.003, 800), rng.uniform(-0.03, 0.03, 800)]
    other = wall + rng.normal(0.0, 0.0005, wall.shape)  # another sample of the same wall
    T = np.eye(4)
    along = make_pose(rot_z(np.pi / 2)[:3, :3], np.zeros(3))
    air = make_pose(np.eye(3), (0.0, 0.0, 0.3))
    assert grasp_mismatch(T, wall, T, other) < Corrections().grasp_mismatch_ok_m  # sparse samples: not 0
    assert grasp_mismatch(T, wall, along, other) > 0.004
    assert grasp_mismatch(T, wall, air, other) == pytest.approx(0.01)


def test_a_rim_grasp_turned_along_the_wall_loses_to_the_registered_demo_grasp():
    """TableClear seed 5, mug_0: the mug field trained on random views put the rim grasp a quarter turn
    round the rim from where its heading fits (closing axis 50 deg off the wall's normal: the fingers
    would slide along the wall); the shipped field's is about 20 deg off. With the grasp check the
    registered demo grasp wins and closes across the wall, no worse than the field's."""
    _require_weights("mug")
    pick, clouds, T_world_mug, _ = _pick_scene("mug_rim_bin.npz", "table_clear.pddl", 5, "mug_0")

    def off_normal_deg(T_world_ee: np.ndarray) -> float:
        """Angle between the closing axis and the wall's normal (the radial direction) at the grasp."""
        T = invert_pose(T_world_mug) @ T_world_ee
        radial = T[:2, 3] / np.linalg.norm(T[:2, 3])
        closing = T[:2, 1] / np.linalg.norm(T[:2, 1])
        return float(np.degrees(np.arccos(min(1.0, abs(float(radial @ closing))))))

    def adapt(c: Corrections, next_skill=None):
        return adapt_skill(pick, clouds, {"mug": "mug_0"}, next_skill=next_skill,
                           settings=AdaptSettings(n_starts=8, iters=80, seed=5, corrections=c))

    angles, adapted = {}, {}
    for on in (True, False):
        a = adapted[on] = adapt(Corrections(grasp_check=on))
        angles[on] = off_normal_deg(a.T_world_ee[-1])
        assert ("grasp_registration" in a.meta) is on, a.meta
        assert a.corrections_summary().get("grasp_check") == ({"fired": True, "taken": True} if on else None)
        if on:  # both candidates' mismatches are recorded, the taken one the lower
            d = a.corrections_detail()["grasp_check"]
            assert d["registration_mismatch_m"] < d["field_mismatch_m"] - Corrections().grasp_take_margin_m, d
    assert angles[True] < 25.0 and angles[True] <= angles[False] + 5.0, angles
    # A take margin wider than the registration's lead keeps the field's grasp: checked, not taken.
    lead = d["field_mismatch_m"] - d["registration_mismatch_m"]
    kept = adapt(Corrections(grasp_take_margin_m=lead + 0.0005))
    assert kept.corrections_summary()["grasp_check"] == {"fired": True, "taken": False}
    assert "grasp_registration" not in kept.meta
    np.testing.assert_allclose(kept.T_world_ee, adapted[False].T_world_ee, atol=1e-9)
    # Before a tight placement the registration's lead counts, however small.
    frame_skills = SkillLibrary().add_demo(TABLETOP_DEMOS / "frame_stand.npz")
    tight = next(s for s in frame_skills if s.label == "frame_stand_insert")
    taken = adapt(Corrections(grasp_take_margin_m=lead + 0.0005), next_skill=tight)
    assert taken.corrections_summary()["grasp_check"] == {"fired": True, "taken": True}
    assert taken.corrections_detail()["grasp_check"]["take_margin_m"] == 0.0  # recorded with the mismatches
    assert kept.corrections_detail()["grasp_check"]["take_margin_m"] == pytest.approx(lead + 0.0005)
    np.testing.assert_allclose(taken.T_world_ee, adapted[True].T_world_ee, atol=1e-9)


def test_a_placement_is_tight_where_the_demo_objects_touch_over_many_points():
    """A peg in its hole and a ring on a hook are tight (the in-hand check and the grasp check's margin
    treat the pick before them so); a mug set into a cabinet or a bin touches it in a few points."""
    tight = {}
    for demo in ("frame_stand", "tool_hang", "mug_handle_cabinet", "mug_rim_bin"):
        for s in SkillLibrary().add_demo(TABLETOP_DEMOS / f"{demo}.npz"):
            tight[s.label] = tight_placement(s, Corrections())
    assert tight == {"frame_pick": False, "frame_stand_insert": True, "tool_pick": False, "tool_hang": True,
                     "mug_handle_pick": False, "mug_cabinet_insert": False, "mug_rim_pick": False,
                     "mug_bin_place": False}, tight
    assert not tight_placement(next(iter(SkillLibrary().add_demo(TABLETOP_DEMOS / "frame_stand.npz"))),
                               Corrections.off())  # a pick, whatever the settings


def test_local_correction_registers_the_meeting_region_and_refuses_large_jumps():
    """A post (the target) observed where the field put it 8 mm and 10 deg off: the correction moves the
    pose back; an answer 10 cm off is not a refinement and gets None."""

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


def test_a_grasp_the_field_puts_beside_the_object_falls_back_to_the_registered_demo_grasp():
    """ToolHang seed 8, the tool lying flat as the cameras see it, with the latent-frame tool field shipped
    before the pca one (kept in results/issue23/weights/tool-random-views/; the shipped field grasps this
    tool well): its grasp lands beside the handle bar (nothing between the pads, 54 mm / 150 deg off the
    ground-truth handle grasp); the fallback takes the demo grasp on the registered tool cloud, within 15 mm
    (along the bar, where the grasp may slide) and 5 deg."""
    import functools

    from nodtamp.tasks.tool_hang import tool_grasp_tcp

    old = ROOT / "results" / "issue23" / "weights" / "tool-random-views"
    if not (old / "tool.pt").exists():
        pytest.skip("the latent-frame tool field is not in this checkout")
    provider = functools.partial(load_model, weights_dir=old)
    pick, clouds, T_world_tool, tool = _pick_scene("tool_hang.npz", "tool_hang.pddl", 8, "tool", provider)
    want = T_world_tool @ tool_grasp_tcp(tool)
    errors = {}
    for on in (True, False):
        a = adapt_skill(pick, clouds, model_provider=provider,
                        settings=AdaptSettings(corrections=Corrections(grasp_check=on)))
        assert ("grasp_registration" in a.meta) is on
        assert a.corrections_summary().get("grasp_check") == ({"fired": True, "taken": True} if on else None)
        dt, dr = pose_distance(a.T_world_ee[-1], want)
        # A parallel-jaw grasp turned half a turn about its approach axis is the same grasp.
        dr2 = pose_distance(a.T_world_ee[-1] @ np.diag([-1.0, -1.0, 1.0, 1.0]), want)[1]
        errors[on] = (float(dt) * 1000, float(np.degrees(min(dr, dr2))))
    assert errors[True][0] < 15.0 and errors[True][1] < 5.0, errors
    assert errors[False][0] > 30.0, errors


def test_a_held_frame_the_field_misplaces_is_placed_by_registering_the_demo_frame():
    """ToolHang seed 3, the frame field's latent frame as given (``frame_fit="none"``, as it was shipped
    first): its query frame on the held frame ends at descriptor distance 0.89 and beyond the local
    correction's reach, and the plan put the peg 70 mm from the stand's hole. With the registration
    fallback the demo's whole frame registered onto the observed one places it, and the peg's planned tip
    is within a few mm of the ground truth. (The shipped field's settled frame places it without the
    fallback; the fallback is for a field that misreads its object, as this one did.)"""
    _require_weights("frame", "stand")
    from nodtamp.solve import SolveSettings
    from nodtamp.tasks.tool_hang import frame_stand_pose

    problem = nodtamp.load_problem(ROOT / "problems" / "tool_hang.pddl")
    backend = make_backend(problem, 3)
    try:  # the clouds as solve makes them
        clouds = segment_point_clouds(backend.observe(), SolveSettings().n_points, rng=np.random.default_rng(3))
        T_world_frame, T_world_stand = backend.world.get_pose("frame"), backend.world.get_pose("stand")
        frame, stand = backend.world.object("frame").instance, backend.world.object("stand").instance
    finally:
        backend.close()
    T_tip = frame_stand_pose(frame, stand, T_world_stand) @ frame.frame("peg_tip")
    frame_field = copy.deepcopy(load_model("frame"))  # a copy: the shipped model stays as it is
    frame_field.cfg = dataclasses.replace(frame_field.cfg, frame_fit="none")

    def unsettled(category):
        return frame_field if category == "frame" else load_model(category)

    # The skills solve uses, their features read by the same field.
    skills = {s.label: s for s in SkillLibrary(model_provider=unsettled).add_demo(
        Path(problem.domain_dir) / "demos" / "frame_stand.npz")}
    pick, insert = skills["frame_pick"], skills["frame_stand_insert"]
    tips = {}
    for on in (True, False):
        # The registrations of the grasp check, the held frame and the target key pose on / off together.
        fallbacks = Corrections(grasp_check=on, held_registration=on, target_registration=on)
        settings = AdaptSettings(n_starts=8, iters=80, seed=3, corrections=fallbacks)
        a_pick, a_ins = adapt_sequence([(pick, None), (insert, None)], clouds, settings=settings,
                                       model_provider=unsettled)
        assert ("held_registration" in a_ins.meta) is on, a_ins.meta
        used = a_ins.corrections_summary()
        assert used.get("held_registration") == ({"fired": True, "taken": True} if on else None), used
        T_plan = a_ins.T_world_ee[-1] @ invert_pose(a_pick.T_world_ee[-1]) @ T_world_frame
        tips[on] = 1000 * float(np.linalg.norm((T_plan @ frame.frame("peg_tip"))[:3, 3] - T_tip[:3, 3]))
    assert tips[True] < 6.0 and tips[False] > 30.0, tips
