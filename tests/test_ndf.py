"""NDF: equivariance, descriptor shapes, optimiser, shipped weights, training/resume, bad inputs."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from nodtamp.bench.metrics import grasp_error, surface_cloud
from nodtamp.bench.ndf import approach_trajectory
from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.geometry import axis_angle_to_matrix, invert_pose, make_pose, pose_distance, random_pose, random_rotation
from nodtamp.ndf import (
    DescriptorField,
    NDFConfig,
    NDFModel,
    NoMinimumError,
    OptimizeResult,
    adapt_trajectory,
    descriptor,
    gripper_query_points,
    load_model,
    ndf_optimize,
)
from nodtamp.ndf.gauss_newton import gauss_newton_poses
from nodtamp.ndf.inspect import occupancy_iou_report
from nodtamp.ndf.layers import VNLeakyReLU, VNLinearLeakyReLU
from nodtamp.ndf.model import principal_frame
from nodtamp.ndf.optimize import optimize_poses
from nodtamp.ndf.poses import yaw_offsets, yaw_start_poses
from nodtamp.ndf.training import OccupancyDataset, TrainConfig, partial_view, tabletop_view, train
from nodtamp.ndf.weights import WEIGHTS_DIR
from nodtamp.shapes import get_family


@pytest.fixture(scope="module")
def mug_model() -> NDFModel:
    return load_model("mug")


@pytest.fixture(scope="module")
def demo_mug():
    return get_family("mug").demo_instance()


def _rot(seed: int) -> torch.Tensor:
    return torch.tensor(random_rotation(np.random.default_rng(seed)), dtype=torch.float32)


def test_vn_layers_are_rotation_equivariant():
    torch.manual_seed(0)
    x = torch.randn(4, 10, 8, 3)
    R = _rot(1)
    for layer in (VNLeakyReLU(8), VNLinearLeakyReLU(8, 5).eval()):
        assert torch.allclose(layer(x @ R.T), layer(x) @ R.T, atol=1e-5)


def test_encoder_equivariant_and_descriptor_invariant(small_model):
    rng = np.random.default_rng(0)
    P = torch.tensor(rng.normal(size=(300, 3)) * 0.05, dtype=torch.float32)
    R, t = _rot(2), torch.tensor([0.3, -0.1, 0.2])
    with torch.no_grad():
        z0 = small_model.encode(P).latent
        z1 = small_model.encode(P @ R.T + t).latent
    assert torch.allclose(z1, z0 @ R.T, atol=1e-4)
    T = random_pose(rng, 0.05)
    g = make_pose(R.double().numpy(), t.double().numpy())
    qp = gripper_query_points(50)
    d0 = descriptor(small_model, P.numpy(), T, qp)
    d1 = descriptor(small_model, (P @ R.T + t).numpy(), g @ T, qp)
    assert np.linalg.norm(d1 - d0) / np.linalg.norm(d0) < 1e-4


def test_principal_frame_is_a_rotation_that_turns_with_the_cloud():
    rng = np.random.default_rng(3)
    # Anisotropic and skewed along every axis, so no axis or sign is ambiguous.
    P = rng.gamma(2.0, size=(400, 3)) * np.array([0.05, 0.03, 0.015])
    P = torch.tensor(P - P.mean(0), dtype=torch.float32)[None]
    R = _rot(4)
    F0, F1 = principal_frame(P)[0], principal_frame(P @ R.T)[0]
    assert torch.allclose(F0.T @ F0, torch.eye(3), atol=1e-5) and torch.det(F0) > 0
    assert torch.allclose(F1, R @ F0, atol=1e-4)


def test_pca_frame_model_descriptor_is_invariant():
    torch.manual_seed(0)
    model = NDFModel(NDFConfig(latent_channels=16, encoder_channels=16, edge_channels=8, hidden=32,
                               frame="pca")).eval()
    rng = np.random.default_rng(5)
    P = rng.gamma(2.0, size=(300, 3)) * np.array([0.05, 0.03, 0.015])
    R = _rot(6).double().numpy()
    g = make_pose(R, np.array([0.2, 0.1, -0.3]))
    T, qp = random_pose(rng, 0.05), gripper_query_points(50)
    d0 = descriptor(model, P, T, qp)
    d1 = descriptor(model, P @ R.T + g[:3, 3], g @ T, qp)
    assert np.linalg.norm(d1 - d0) / np.linalg.norm(d0) < 1e-4
    with pytest.raises(InvalidInputError, match="NDFConfig.frame.*latent"):
        NDFConfig(frame="gram")


def test_descriptor_shapes_and_norm(small_model):
    P = np.random.default_rng(0).normal(size=(200, 3)) * 0.05
    field = DescriptorField.build(small_model, P, gripper_query_points(40))
    z = field(torch.tensor(random_pose(np.random.default_rng(1), 0.05, size=5), dtype=torch.float32))
    assert z.shape == (5, 40 * small_model.descriptor_dim) == (5, field.dim)
    assert torch.allclose(z.norm(dim=-1), torch.ones(5), atol=1e-5)


def test_bad_inputs_raise_clear_errors(small_model):
    qp = gripper_query_points(10)
    with pytest.raises(InvalidInputError, match="points"):
        descriptor(small_model, np.zeros((0, 3)), np.eye(4), qp)
    with pytest.raises(InvalidInputError, match="NaN"):
        descriptor(small_model, np.full((50, 3), np.nan), np.eye(4), qp)
    with pytest.raises(InvalidInputError, match="shape"):
        descriptor(small_model, np.zeros((50, 2)), np.eye(4), qp)
    with pytest.raises(InvalidInputError, match="query_points"):
        descriptor(small_model, np.random.rand(50, 3), np.eye(4), np.zeros((10, 2)))
    P = np.random.rand(50, 3)
    with pytest.raises(InvalidInputError, match="target_z"):
        ndf_optimize(small_model, P, np.zeros(7), qp, n_starts=2, iters=1)
    with pytest.raises(UnknownNameError, match="batched"):
        adapt_trajectory(small_model, P, np.zeros((2, 10 * small_model.descriptor_dim)), qp, mode="fast")
    with pytest.raises(UnknownNameError, match="teapot.*valid choices"):
        load_model("teapot")


def test_partial_view_is_a_visible_subset():
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    view = partial_view(sphere, rng, n_cameras=1)
    assert 0.2 * len(sphere) < len(view) < 0.8 * len(sphere)


def test_a_tabletop_view_sees_a_standing_object_from_above_only():
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(4000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    sphere[:, 2] += 1.0  # standing on z = 0
    view = tabletop_view(sphere, rng, n_cameras=4)
    assert 0.3 * len(sphere) < len(view) < 0.9 * len(sphere)
    # A camera 30-70 deg above the horizon sees the hemisphere facing it, no lower than 1 - cos(30 deg).
    assert view[:, 2].min() > 1.0 - np.cos(np.radians(30.0)) - 0.02
    assert (sphere[:, 2] < 0.1).sum() > 0
    assert len(tabletop_view(sphere, rng, n_cameras=1)) < len(view)


def test_the_view_bank_mixes_tabletop_and_random_views_as_configured():
    mugs = get_family("mug").train_instances()[:1]
    cfg = TrainConfig(category="mug", surface_samples=512, views_per_instance=4, tabletop_views=0.5)
    data = OccupancyDataset(mugs, cfg, np.random.default_rng(0))
    # Cameras above the base: the tabletop views (the last two) see nothing within 3 mm of it.
    assert [bool(v[:, 2].min() > 0.003 - 1e-9) for v in data.views[0][2:]] == [True, True]
    assert len(data.views[0]) == 4


def test_training_checkpoints_and_resumes(tmp_path):
    mugs = get_family("mug").train_instances()[:2]
    cfg = TrainConfig(category="mug", steps=2, batch_size=2, cloud_points=64, query_points=64,
                      surface_samples=512, views_per_instance=2, checkpoint_every=1,
                      model=NDFConfig(latent_channels=8, encoder_channels=8, edge_channels=4, hidden=16))
    train(cfg, tmp_path, instances=mugs, progress=False)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["step"] == 2
    cfg4 = TrainConfig(**{**cfg.__dict__, "steps": 4})
    train(cfg4, tmp_path, instances=mugs, progress=False)
    log = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [entry["step"] for entry in log] == [1, 2, 3, 4]  # resumed at 2, not restarted
    other = TrainConfig(**{**cfg4.__dict__, "steps": 6, "model": dataclasses.replace(cfg.model, frame="pca")})
    with pytest.raises(InvalidInputError, match="frame"):
        train(other, tmp_path, instances=mugs, progress=False)


def test_shipped_weights_reproduce_recorded_iou(mug_model):
    meta = json.loads((WEIGHTS_DIR / "mug.json").read_text())
    report = occupancy_iou_report(mug_model, "mug", seed=0)
    assert abs(report["iou_full"] - meta["iou"]["iou_full"]) < 0.02
    # Regression floor for the shipped weights (measured 0.32 after 3000 CPU steps); the 0.85 target
    # is a benchmark figure (nodtamp bench ndf), not a test. An untrained model scores ~0.
    assert report["iou_full"] > 0.25


def _handle_grasp_descriptor(model, mug, rng):
    """Gripper query points, a full cloud of ``mug`` at the origin, its handle grasp and that grasp's descriptor."""
    qp = gripper_query_points()
    P = surface_cloud(mug, np.eye(4), 1024, rng)
    T_grasp = mug.frame("handle_grasp")
    return qp, P, T_grasp, descriptor(model, P, T_grasp, qp)


def test_optimizer_recovers_a_rigid_transform_of_the_same_cloud(mug_model, demo_mug):
    rng = np.random.default_rng(3)
    qp, P, T_grasp, z = _handle_grasp_descriptor(mug_model, demo_mug, rng)
    g = random_pose(rng, 0.3)
    res = ndf_optimize(mug_model, P @ g[:3, :3].T + g[:3, 3], z, qp, n_starts=16, iters=300, rng=rng, dof="se3")
    mm, deg = grasp_error(res.best_pose, g @ T_grasp)
    assert mm <= 3.0 and deg <= 3.0, (mm, deg)


def test_restricted_dof_keeps_the_tilt_and_finds_a_yawed_pose(mug_model, demo_mug):
    """dof="xyz_yaw": only translation and a turn about world z; the query frame's tilt is the reference's."""
    rng = np.random.default_rng(5)
    qp, P, T_grasp, z = _handle_grasp_descriptor(mug_model, demo_mug, rng)
    g = make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, 1.1])), np.array([0.1, -0.05, 0.0]))
    Pg = P @ g[:3, :3].T + g[:3, 3]
    ref = T_grasp.copy()
    ref[:3, 3] += Pg.mean(0) - P.mean(0)
    res = ndf_optimize(mug_model, Pg, z, qp, n_starts=8, iters=120, rng=rng, dof="xyz_yaw", reference_pose=ref)
    up = np.array([0.0, 0.0, 1.0])
    for T in res.poses:  # every start, not only the best, keeps the tilt
        assert np.allclose(T[:3, :3].T @ up, T_grasp[:3, :3].T @ up, atol=1e-4)
    mm, deg = grasp_error(res.best_pose, g @ T_grasp)
    assert mm <= 5.0 and deg <= 5.0, (mm, deg)
    # Straight from a tilted init pose on a small random field: the tilt is untouched, the pose moves.
    init = random_pose(rng, 0.05, size=3)
    field = DescriptorField.build(mug_model, Pg, qp)
    poses, _ = optimize_poses(field, torch.as_tensor(np.tile(z, (3, 1)), dtype=torch.float32), init, 20,
                              dof="xyz_yaw")
    assert np.allclose(np.einsum("bji,j->bi", poses[:, :3, :3], up), np.einsum("bji,j->bi", init[:, :3, :3], up),
                       atol=1e-4)
    assert np.max(pose_distance(poses, init)[1]) > 1e-3
    with pytest.raises(InvalidInputError, match="reference_pose"):
        ndf_optimize(mug_model, Pg, z, qp, n_starts=2, iters=1, dof="xyz_yaw")
    with pytest.raises(UnknownNameError, match="xyz_yaw"):
        ndf_optimize(mug_model, Pg, z, qp, n_starts=2, iters=1, dof="yaw")


def test_gauss_newton_refinement_converges_in_few_steps_and_keeps_its_bounds(mug_model, demo_mug):
    """Gauss-Newton from 1 cm / 6 deg off the grasp whose descriptor is the target: 8 steps land where Adam's
    150 do, on the grasp; ``xyz_yaw`` keeps the tilt and ``max_turn`` bounds the turn."""
    rng = np.random.default_rng(11)
    qp, P, T_grasp, z = _handle_grasp_descriptor(mug_model, demo_mug, rng)
    field = DescriptorField.build(mug_model, P, qp)
    off = make_pose(axis_angle_to_matrix(np.radians(6.0) * np.array([0.6, 0.0, 0.8])), [0.006, -0.005, 0.006])
    init = (off @ T_grasp)[None]
    zt = torch.as_tensor(z[None], dtype=torch.float32)
    gn, gn_loss = gauss_newton_poses(field, zt, init, 8)
    adam, adam_loss = optimize_poses(field, zt, init, 150)
    mm, deg = grasp_error(gn[0], T_grasp)
    assert mm <= 2.0 and deg <= 2.0, (mm, deg)
    assert gn_loss[0] <= adam_loss[0] + 0.01 and gn_loss[0] < 0.5 * descriptor_distance(field, zt, init)
    # Restricted family: the tilt stays the init's, the yaw stays within max_turn of the init.
    up = np.array([0.0, 0.0, 1.0])
    yawed = make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, 0.3])), [0.0, 0.0, 0.0]) @ T_grasp
    yawed[:3, 3] = T_grasp[:3, 3]
    r, _ = gauss_newton_poses(field, zt, yawed[None], 8, dof="xyz_yaw", max_turn=0.1)
    assert np.allclose(r[0, :3, :3].T @ up, yawed[:3, :3].T @ up, atol=1e-4)
    turn = yaw_offsets(r, yawed)[0]
    assert -0.1 - 1e-4 <= turn <= 0.1 + 1e-4 and turn < -0.05, turn  # turned back toward the grasp, bounded
    with pytest.raises(UnknownNameError, match="gauss_newton"):
        adapt_trajectory(mug_model, P, z[None], qp, refiner="newton")



def test_gauss_newton_refines_each_pose_as_if_alone(mug_model, demo_mug):
    """A batch of poses, some near their minimum and some far (they need more steps), comes out pose for pose
    as each refined alone -- in the full and the restricted family, with a tilt prior and yaw bounds."""
    rng = np.random.default_rng(12)
    qp, P, T_grasp, z = _handle_grasp_descriptor(mug_model, demo_mug, rng)
    field = DescriptorField.build(mug_model, P, qp)
    init = np.stack([make_pose(axis_angle_to_matrix(np.radians(d) * np.array([0.6, 0.0, 0.8])), [s, -s, s]) @ T_grasp
                     for d, s in ((0.5, 0.0005), (6.0, 0.006), (15.0, 0.02), (2.0, 0.002))])
    zt = torch.as_tensor(np.tile(z, (len(init), 1)), dtype=torch.float32)
    for kw in ({}, {"tilt_weight": 0.5}, {"dof": "xyz_yaw", "max_turn": 0.1, "yaw_anchor": T_grasp}):
        batch, batch_loss = gauss_newton_poses(field, zt, init, 8, **kw)
        alone = [gauss_newton_poses(field, zt[i : i + 1], init[i : i + 1], 8, **kw) for i in range(len(init))]
        assert np.allclose(batch, np.concatenate([a[0] for a in alone]), atol=1e-5), kw
        assert np.allclose(batch_loss, np.concatenate([a[1] for a in alone]), atol=1e-5), kw
    # the far pose needs more steps than the near one: cut to two steps, only the far one ends elsewhere
    full, _ = gauss_newton_poses(field, zt, init, 8)
    few, _ = gauss_newton_poses(field, zt, init, 2)
    moved_mm = pose_distance(few, full)[0] * 1000
    assert moved_mm[2] > 0.1 and moved_mm[0] < 0.01, moved_mm

def descriptor_distance(field, z, T) -> float:
    with torch.no_grad():
        return float((field(torch.as_tensor(T, dtype=torch.float32)) - z).norm(dim=-1)[0])


def _handle_approach(model, mug, n: int, rng: np.random.Generator):
    """Query points, the mug's surface cloud, an n-pose approach to its handle grasp and its features."""
    qp = gripper_query_points()
    P = surface_cloud(mug, np.eye(4), 1024, rng)
    traj = approach_trajectory(mug.frame("handle_grasp"), n=n, back_off=0.04)
    return qp, P, traj, descriptor(model, P, traj, qp)


def test_batched_trajectory_follows_a_moved_cloud(mug_model, demo_mug):
    rng = np.random.default_rng(4)
    qp, P, traj, Z = _handle_approach(mug_model, demo_mug, 6, rng)
    g = random_pose(rng, 0.3)
    moved = P @ g[:3, :3].T + g[:3, 3]
    res = adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, rng=np.random.default_rng(5), dof="se3")
    dt, _ = pose_distance(res.poses, g @ traj)
    assert res.poses.shape == (6, 4, 4)
    assert np.max(dt) < 0.01, dt
    # The localisation's fine stage by Gauss-Newton instead of Adam finds the same trajectory.
    gn = adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, rng=np.random.default_rng(5), dof="se3",
                          localize_refiner="gauss_newton")
    assert np.max(pose_distance(gn.poses, g @ traj)[0]) < 0.01
    with pytest.raises(UnknownNameError, match="localize|pose refiner"):
        adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, localize_refiner="lbfgs")
    # The key pose refined alone, the others carried rigidly onto it: the same key pose, the demo's shape.
    rigid = adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, rng=np.random.default_rng(5), dof="se3",
                             others="rigid")
    np.testing.assert_allclose(rigid.poses[-1], res.poses[-1], atol=1e-5)
    assert abs(rigid.losses[-1] - res.losses[-1]) < 1e-5 and np.all(rigid.losses >= 0)
    np.testing.assert_allclose(invert_pose(rigid.poses[-1]) @ rigid.poses, invert_pose(traj[-1]) @ traj, atol=1e-6)
    with pytest.raises(UnknownNameError, match="other poses"):
        adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, others="frozen")
    with pytest.raises(InvalidInputError, match="others"):
        adapt_trajectory(mug_model, moved, Z, qp, demo_poses=traj, mode="sequential", others="rigid")


def test_yaw_window_keeps_the_starts_near_the_reference_heading():
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(200, 3)) * 0.05
    T_ref = np.eye(4)
    T_ref[:3, 3] = (0.1, 0.0, 0.0)
    starts = yaw_start_poses(cloud, T_ref, 5, rng, yaw_window=np.radians(30), spread=0.0)
    yaws = np.degrees(np.arctan2(starts[:, 1, 0], starts[:, 0, 0]))
    assert np.allclose(yaws, np.linspace(-30, 30, 5), atol=1e-6)
    assert np.allclose(starts[:, 2, 2], 1.0)  # the tilt is the reference's
    full = yaw_start_poses(cloud, T_ref, 8, rng)
    assert np.ptp(np.degrees(np.arctan2(full[:, 1, 0], full[:, 0, 0]))) > 250


def test_yaw_window_bounds_the_answer_not_only_the_starts(mug_model, demo_mug):
    """The descriptor's optimum is 60 deg from the reference; a 20 deg window keeps every answer within it."""
    rng = np.random.default_rng(5)
    qp, P, T_grasp, z = _handle_grasp_descriptor(mug_model, demo_mug, rng)
    turn = make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(60.0)])), np.zeros(3))
    ref = turn @ T_grasp  # a reference heading 60 deg away from the true grasp
    ref[:3, 3] = T_grasp[:3, 3]
    free = ndf_optimize(mug_model, P, z, qp, n_starts=8, iters=150, rng=np.random.default_rng(0),
                        dof="xyz_yaw", reference_pose=ref)
    win = np.radians(20.0)
    bounded = ndf_optimize(mug_model, P, z, qp, n_starts=8, iters=150, rng=np.random.default_rng(0),
                           dof="xyz_yaw", reference_pose=ref, yaw_window=win)
    assert np.all(np.abs(yaw_offsets(bounded.poses, ref)) <= win + 2e-3)  # float32 steps
    assert bounded.admissible is not None and bounded.admissible.all()
    # unbounded, the search leaves the reference's heading for the true one (so the bound did something)
    assert abs(yaw_offsets(free.best_pose[None], ref)[0]) > 2 * win


def test_minima_are_the_distinct_solutions_best_first():
    poses = np.tile(np.eye(4), (5, 1, 1))
    poses[1, :3, 3] = [0.005, 0, 0]  # the best one's minimum again
    poses[2, :3, 3] = [0.05, 0, 0]  # another place
    poses[3, :3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))  # the best one turned half a turn
    poses[4, :3, :3] = axis_angle_to_matrix(np.array([0.0, 0.0, 0.2]))  # 11 degrees from the best one
    res = OptimizeResult(poses=poses, losses=np.array([0.1, 0.12, 0.3, 0.2, 0.15]))
    assert res.minima().tolist() == [0, 3, 2]
    assert res.minima(min_turn_deg=5.0).tolist() == [0, 4, 3, 2]
    bounded = OptimizeResult(poses=poses, losses=res.losses, admissible=np.array([False, True, True, False, True]))
    assert bounded.minima().tolist() == [bounded.best_index, 2] == [1, 2]


def test_a_trajectory_can_be_built_on_the_next_minimum(mug_model, demo_mug):
    qp, P, traj, Z = _handle_approach(mug_model, demo_mug, 3, np.random.default_rng(4))
    kw = dict(demo_poses=traj, dof="se3", n_starts=6, iters=60)
    best = adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), **kw)
    second = adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), rank=1, **kw)
    dt, da = pose_distance(best.poses[-1], second.poses[-1])
    assert dt > 0.02 or np.degrees(da) > 30.0, (dt, da)  # another minimum, not the best one again
    assert best.losses[-1] <= second.losses[-1] + 1e-3
    with pytest.raises(NoMinimumError, match="rank 6"):
        adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), rank=6, **kw)
    with pytest.raises(InvalidInputError, match="rank"):
        adapt_trajectory(mug_model, P, Z, qp, rank=-1, **kw)


def test_the_next_minimum_reuses_the_random_start_solve(mug_model, demo_mug):
    from nodtamp.ndf import trajectory

    qp, P, traj, Z = _handle_approach(mug_model, demo_mug, 3, np.random.default_rng(4))
    kw = dict(demo_poses=traj, dof="se3", n_starts=6, iters=60)
    trajectory.clear_localize_cache()
    best = adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), **kw)
    fresh = adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), rank=1, **kw)
    assert not np.array_equal(best.poses, fresh.poses)
    assert len(trajectory._LOCALIZE_CACHE[mug_model]) == 1
    rng = np.random.default_rng(5)
    again = adapt_trajectory(mug_model, P, Z, qp, rng=rng, rank=1, **kw)
    assert np.array_equal(fresh.poses, again.poses)
    assert len(trajectory._LOCALIZE_CACHE[mug_model]) == 1  # the same solve: no new entry
    # A hit leaves the generator where the solve would have.
    uncached = np.random.default_rng(5)
    adapt_trajectory(mug_model, P, Z, qp, rng=uncached, cached=False, **kw)
    assert rng.bit_generator.state == uncached.bit_generator.state
    # Another cloud or other starts are another solve.
    adapt_trajectory(mug_model, P + 0.01, Z, qp, rng=np.random.default_rng(5), rank=1, **kw)
    adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(6), rank=1, **kw)
    assert len(trajectory._LOCALIZE_CACHE[mug_model]) == 3
    # Timings forget them: the same call then solves again (a bench repeat must not reuse the solve).
    trajectory.clear_localize_cache()
    assert mug_model not in trajectory._LOCALIZE_CACHE
    adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), rank=1, **kw)
    assert len(trajectory._LOCALIZE_CACHE[mug_model]) == 1


def test_an_adapted_trajectory_is_kept_and_given_again(mug_model, demo_mug):
    """The same call twice: the second is the first's answer (equal poses and losses, copies a caller may
    change), no new solve, and the generator left where the solve leaves it; any other input is a new solve."""
    from nodtamp.ndf import trajectory

    qp, P, traj, Z = _handle_approach(mug_model, demo_mug, 4, np.random.default_rng(4))
    kw = dict(demo_poses=traj, dof="se3", n_starts=6, iters=40)
    trajectory.clear_localize_cache()
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    first = adapt_trajectory(mug_model, P, Z, qp, rng=rng_a, **kw)
    first.poses[:] = 0.0  # a caller that writes into its answer does not change the kept one
    again = adapt_trajectory(mug_model, P, Z, qp, rng=rng_b, **kw)
    uncached = adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), cached=False, **kw)
    assert len(trajectory._TRAJECTORY_CACHE[mug_model]) == 1
    assert rng_a.bit_generator.state == rng_b.bit_generator.state
    np.testing.assert_allclose(again.poses, uncached.poses, atol=1e-5)  # the reference path, float32 apart
    np.testing.assert_array_equal(again.losses, adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5),
                                                                 **kw).losses)
    adapt_trajectory(mug_model, P, Z[:, ::-1].copy(), qp, rng=np.random.default_rng(5), **kw)
    adapt_trajectory(mug_model, P, Z, qp, rng=np.random.default_rng(5), refine_iters=3, **kw)
    assert len(trajectory._TRAJECTORY_CACHE[mug_model]) == 3


def test_contrastive_consistency_rewards_matching_views_only():
    from nodtamp.ndf.training import contrastive_consistency

    d = torch.nn.functional.normalize(torch.randn(2, 16, 8, generator=torch.Generator().manual_seed(0)), dim=-1)
    same = contrastive_consistency(d, d, 0.1)
    shuffled = contrastive_consistency(d, d[:, torch.randperm(16, generator=torch.Generator().manual_seed(1))], 0.1)
    assert float(same) < 0.5 * np.log(16) < float(shuffled)


def test_training_with_consistency_starts_from_given_weights(tmp_path):
    from nodtamp.ndf.weights import export_weights

    mugs = get_family("mug").train_instances()[:2]
    small = NDFConfig(latent_channels=8, encoder_channels=8, edge_channels=4, hidden=16)
    cfg = TrainConfig(category="mug", steps=1, batch_size=2, cloud_points=64, query_points=64,
                      surface_samples=512, views_per_instance=2, checkpoint_every=1, model=small)
    base = train(cfg, tmp_path / "base", instances=mugs, progress=False)
    weights = export_weights(base, cfg, tmp_path / "base", out_dir=tmp_path / "w")
    tuned_cfg = dataclasses.replace(cfg, consistency_weight=0.1, consistency_queries=16, init_from=str(weights))
    tuned = train(tuned_cfg, tmp_path / "tuned", instances=mugs, progress=False)
    log = json.loads((tmp_path / "tuned" / "log.jsonl").read_text().splitlines()[-1])
    assert log["consistency"] is not None and np.isfinite(log["consistency"])
    # One small step from the given weights, not from a fresh initialisation (batch-norm statistics move more).
    drift = max(float((a - b).detach().abs().max()) for a, b in zip(base.parameters(), tuned.parameters(), strict=True))
    assert drift < 0.01
    other = dataclasses.replace(tuned_cfg, model=dataclasses.replace(small, hidden=24))
    with pytest.raises(InvalidInputError, match="init_from"):
        train(other, tmp_path / "other", instances=mugs, progress=False)
