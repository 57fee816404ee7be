"""Adaptation (Algorithm 1): mechanics, constraints, the upright prior, rigid copies with trained fields."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import invert_pose, make_pose, pose_distance, rot_z
from nodtamp.ndf import WEIGHTS_DIR, load_model
from nodtamp.ndf.descriptor import clear_encode_cache, encode_cache_info
from nodtamp.perception import PointCloud
from nodtamp.skills import (
    GRIPPER,
    AdaptationError,
    AdaptSettings,
    Corrections,
    adapt_sequence,
    adapt_skill,
    extract_skill,
    read_demo,
    segment_demo,
)
from nodtamp.skills.adaptation import bind_parameters, observed_points
from nodtamp.skills.corrections import Correction

torch.set_num_threads(1)

DEMO_DIR = Path(__file__).resolve().parents[1] / "domains" / "tabletop" / "demos"
# A rigid move of the whole scene: yaw 40 degrees and a shift on the table.
A_RIGID = make_pose(rot_z(0.7), np.array([0.08, -0.12, 0.0]))


@pytest.fixture(scope="module")
def demos():
    return {name: read_demo(DEMO_DIR / f"{name}.npz") for name in ("mug_handle_cabinet", "mug_rim_bin")}


def _moved_clouds(demo, A: np.ndarray) -> dict[str, PointCloud]:
    return {n: PointCloud(n, c.category, c.points @ A[:3, :3].T + A[:3, 3]) for n, c in demo.clouds.items()}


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
                       settings=AdaptSettings(n_starts=2, iters=4, refine_iters=10,
                                              corrections=Corrections(rigid_approach=False, grasp_check=False)))
    assert not np.allclose(
        invert_pose(free.T_world_grasp) @ free.T_world_ee, invert_pose(pick.traj[-1]) @ pick.traj, atol=1e-4
    )


def test_each_observed_cloud_is_encoded_once_and_reused_by_every_skill(demos, small_model):
    demo = demos["mug_handle_cabinet"]
    skills = [extract_skill(demo, s, lambda c: small_model) for s in segment_demo(demo)]
    clouds = _moved_clouds(demo, A_RIGID)
    kw = dict(model_provider=lambda c: small_model, settings=AdaptSettings(n_starts=3, iters=6, refine_iters=2))
    clear_encode_cache()
    first = adapt_sequence([(s, None) for s in skills], clouds, **kw)
    info = encode_cache_info(small_model)
    # The pick encodes the mug, the insert finds its query frame on the same mug (a hit) and encodes the cabinet.
    assert info["misses"] == 2 and info["hits"] >= 1, info
    again = adapt_sequence([(s, None) for s in skills], clouds, **kw)
    assert encode_cache_info(small_model)["misses"] == 2
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.T_world_ee, b.T_world_ee)
        np.testing.assert_array_equal(a.losses, b.losses)


def test_bindings_and_observed_points(demos, small_model):
    """Parameters bind to their own names unless told otherwise; an observed cloud is (N >= 8, 3) points."""
    demo = demos["mug_handle_cabinet"]
    ins = extract_skill(demo, segment_demo(demo)[1], lambda c: small_model)
    assert bind_parameters(ins, None) == {"mug": "mug", "cabinet": "cabinet"}
    assert bind_parameters(ins, {"cabinet": "cab_0"}) == {"mug": "mug", "cabinet": "cab_0"}
    with pytest.raises(UnknownNameError):
        bind_parameters(ins, {"bin": "bin_0"})
    pts = observed_points({"mug": demo.clouds["mug"]}, "mug")
    assert pts.dtype == float and pts.shape == demo.clouds["mug"].points.shape
    with pytest.raises(UnknownNameError):
        observed_points({"mug": pts}, "cup")
    with pytest.raises(InvalidInputError):
        observed_points({"mug": pts[:5]}, "mug")


@pytest.mark.parametrize("mode", ["batched", "sequential"])
def test_upright_prior_keeps_the_demo_tilt(demos, small_model, mode):
    """The upright prior (default, dof="xyz_yaw"): every adapted pose is a demo pose turned about world z
    and moved."""
    demo = demos["mug_handle_cabinet"]
    pick, ins = (extract_skill(demo, s, lambda c: small_model) for s in segment_demo(demo))
    A = make_pose(rot_z(1.3), np.array([0.05, 0.1, 0.0]))
    clouds = _moved_clouds(demo, A)
    st = AdaptSettings(mode=mode, n_starts=3, iters=6, refine_iters=4)
    assert st.corrections.dof == "xyz_yaw"
    a_pick, a_ins = adapt_sequence([(pick, None), (ins, None)], clouds, model_provider=lambda c: small_model,
                                   settings=st)
    up = np.array([0.0, 0.0, 1.0])

    def tilt(T: np.ndarray) -> np.ndarray:
        return np.einsum("...ji,j->...i", T[..., :3, :3], up)

    np.testing.assert_allclose(tilt(a_pick.T_world_ee), tilt(pick.traj), atol=1e-4)
    np.testing.assert_allclose(tilt(a_ins.T_world_query), tilt(ins.T_world_query), atol=1e-4)
    np.testing.assert_allclose(tilt(a_ins.T_world_query0), tilt(ins.T_world_query0), atol=1e-4)
    se3 = adapt_skill(pick, clouds, model_provider=lambda c: small_model,
                      settings=AdaptSettings(mode=mode, n_starts=3, iters=6, refine_iters=4,
                                             corrections=Corrections(upright_prior=False, grasp_check=False)))
    assert not np.allclose(tilt(se3.T_world_ee), tilt(pick.traj), atol=1e-3)  # the field's own answer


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


def test_rigid_approach_refines_the_key_pose_alone(demos, small_model):
    """With the rigid approach the pick's other poses follow the key pose, so they are not refined: the grasp is
    the one the whole refinement gives, the others the demo's moved onto it, and the log says so."""
    demo = demos["mug_rim_bin"]
    pick = extract_skill(demo, segment_demo(demo)[0], lambda c: small_model)
    clouds = _moved_clouds(demo, A_RIGID)

    def adapted(**flags):
        c = Corrections(grasp_check=False, contact_shift=False, **flags)
        s = AdaptSettings(n_starts=3, iters=6, refine_iters=4, corrections=c)
        return adapt_skill(pick, clouds, model_provider=lambda c: small_model, settings=s)

    rigid, whole = adapted(), adapted(rigid_approach=False)
    np.testing.assert_allclose(rigid.T_world_grasp, whole.T_world_grasp, atol=1e-5)
    assert abs(rigid.losses[-1] - whole.losses[-1]) < 1e-5
    np.testing.assert_allclose(invert_pose(rigid.T_world_grasp) @ rigid.T_world_ee,
                               invert_pose(pick.traj[-1]) @ pick.traj, atol=1e-9)
    assert not np.allclose(rigid.T_world_ee[:-1], whole.T_world_ee[:-1], atol=1e-4)
    uses = {u.name: u for u in rigid.corrections_used}
    assert uses[Correction.RIGID_APPROACH].taken and "max_move_m" not in uses[Correction.RIGID_APPROACH].detail


@pytest.mark.parametrize("name", ["frame_stand", "mug_rim_bin"])
def test_placement_refines_the_whole_trajectory_only_where_no_correction_took_the_key_pose(demos, monkeypatch, name):
    """A placement whose key pose a correction may replace refines that pose first, and the rest only where
    none did (the frame's insertion: target heading and local refinement take it; the mug set into the bin:
    neither applies), with the same answer and the same corrections as refining every pose from the start."""
    import nodtamp.skills.adaptation as adaptation

    demo = demos[name] if name in demos else read_demo(DEMO_DIR / f"{name}.npz")
    _require_weights(*{c.category for c in demo.clouds.values()})
    skills = [extract_skill(demo, s, load_model) for s in segment_demo(demo)]
    clouds = _moved_clouds(demo, A_RIGID)
    for c in (Corrections(), Corrections(target_registration=False, target_heading=False)):
        kw = dict(settings=AdaptSettings(n_starts=3, iters=6, refine_iters=4, corrections=c))
        lazy = adapt_sequence([(s, None) for s in skills], clouds, **kw)[1]
        with monkeypatch.context() as m:
            m.setattr(adaptation, "key_corrections_on", lambda c: False)
            eager = adapt_sequence([(s, None) for s in skills], clouds, **kw)[1]
        np.testing.assert_allclose(lazy.T_world_ee, eager.T_world_ee, atol=1e-5)
        assert lazy.corrections_used == eager.corrections_used
        took_key = any(u.taken and u.name in (Correction.TARGET_HEADING, Correction.LOCAL_REFINEMENT)
                       for u in lazy.corrections_used)
        assert took_key == (name == "frame_stand"), lazy.corrections_used
