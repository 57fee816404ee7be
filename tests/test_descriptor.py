"""The encoded-cloud cache and the folded decoder path give the reference descriptors, and are reused."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nodtamp.geometry import random_pose
from nodtamp.ndf import NDFConfig, NDFModel, gripper_query_points
from nodtamp.ndf.descriptor import DescriptorField, clear_encode_cache, encode_cloud
from nodtamp.ndf.gauss_newton import gauss_newton_poses
from nodtamp.ndf.optimize import optimize_poses

torch.set_num_threads(1)


def _cloud(seed: int = 0, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.gamma(2.0, size=(n, 3)) * np.array([0.05, 0.03, 0.015]) + np.array([0.4, -0.1, 0.05])


def _poses(P: np.ndarray, n: int, seed: int = 1) -> np.ndarray:
    T = random_pose(np.random.default_rng(seed), 0.03, size=n)
    T[:, :3, 3] += P.mean(0)
    return T


@pytest.fixture(scope="module")
def pca_model() -> NDFModel:
    torch.manual_seed(1)
    cfg = NDFConfig(latent_channels=16, encoder_channels=16, edge_channels=8, hidden=32, frame="pca")
    return NDFModel(cfg).eval()


@pytest.mark.parametrize("which", ["latent", "pca"])
def test_folded_path_gives_the_reference_descriptors_and_gradients(small_model, pca_model, which):
    model = small_model if which == "latent" else pca_model
    P, qp = _cloud(), gripper_query_points(40)
    ref = DescriptorField.build(model, P, qp, cached=False)
    fast = DescriptorField.build(model, P, qp)
    assert ref.context is None and fast.context is not None
    T = torch.tensor(_poses(P, 6), dtype=torch.float32, requires_grad=True)
    z_ref, z_fast = ref(T), fast(T)
    assert z_fast.shape == z_ref.shape == (6, fast.dim)
    assert (z_fast - z_ref).abs().max() < 1e-5
    (g_ref,) = torch.autograd.grad((z_ref * z_ref.detach().roll(1, 0)).sum(), [T])
    (g_fast,) = torch.autograd.grad((z_fast * z_ref.detach().roll(1, 0)).sum(), [T])
    assert torch.allclose(g_fast, g_ref, atol=1e-4, rtol=1e-4)
    # One pose (4, 4) and a subset of the query points go the same way.
    with torch.no_grad():
        assert (fast(T[0]) - ref(T[0])).abs().max() < 1e-5
        sub_f, sub_r = fast.with_query_points(fast.query_points[:7]), ref.with_query_points(ref.query_points[:7])
        assert sub_f.context is fast.context and (sub_f(T) - sub_r(T)).abs().max() < 1e-5


def test_a_cloud_is_encoded_once_per_model_and_again_after_its_weights_change():
    torch.manual_seed(2)
    model = NDFModel(NDFConfig(latent_channels=8, encoder_channels=8, edge_channels=4, hidden=16)).eval()
    clear_encode_cache()
    P = torch.tensor(_cloud(3), dtype=torch.float32)
    enc, ctx = encode_cloud(model, P)
    again, _ = encode_cloud(model, P.clone())  # equal content, another tensor
    assert again is enc
    other, _ = encode_cloud(model, P + 0.001)
    assert other is not enc
    # Another model of the same architecture (another category) has its own entry.
    twin = NDFModel(model.cfg).eval()
    assert encode_cloud(twin, P)[0] is not enc
    # An in-place weight update (an optimiser step, a reload) invalidates the entry.
    with torch.no_grad():
        model.encoder.out.weight.mul_(1.5)
    fresh, _ = encode_cloud(model, P)
    assert fresh is not enc and not torch.allclose(fresh.latent, enc.latent)
    with torch.no_grad():
        assert torch.allclose(fresh.latent, model.encode(P).latent)
    assert not fresh.latent.requires_grad and not ctx.in_w.requires_grad
    clear_encode_cache()
    assert encode_cloud(model, P)[0] is not fresh


def test_optimisers_on_the_cached_field_give_the_reference_poses(small_model):
    P, qp = _cloud(4), gripper_query_points(30)
    ref = DescriptorField.build(small_model, P, qp, cached=False)
    fast = DescriptorField.build(small_model, P, qp)
    goal = _poses(P, 4, seed=5)
    with torch.no_grad():
        targets = ref(torch.tensor(goal, dtype=torch.float32))
    init = goal.copy()
    init[:, :3, 3] += 0.01
    for solve in (lambda f: optimize_poses(f, targets, init, 30), lambda f: gauss_newton_poses(f, targets, init, 4)):
        (p_ref, l_ref), (p_fast, l_fast) = solve(ref), solve(fast)
        assert np.abs(p_fast - p_ref).max() < 1e-5 and np.abs(l_fast - l_ref).max() < 1e-5


@pytest.mark.parametrize("mode", ["batched", "sequential"])
def test_adapted_trajectory_on_the_cached_field_is_the_reference_one(small_model, mode):
    from nodtamp.ndf import adapt_trajectory, ndf_optimize

    P, qp = _cloud(6), gripper_query_points(30)
    demo = _poses(P, 3, seed=7)
    with torch.no_grad():
        Z = DescriptorField.build(small_model, P, qp, cached=False)(torch.tensor(demo, dtype=torch.float32)).numpy()
    kw = dict(demo_poses=demo, mode=mode, n_starts=6, iters=12, refine_iters=3)
    ref = adapt_trajectory(small_model, P + 0.02, Z, qp, cached=False, rng=np.random.default_rng(0), **kw)
    fast = adapt_trajectory(small_model, P + 0.02, Z, qp, rng=np.random.default_rng(0), **kw)
    again = adapt_trajectory(small_model, P + 0.02, Z, qp, rng=np.random.default_rng(0), **kw)  # cache hit
    # Positions to 1e-5 m; rotation entries to 1e-4 (0.006 deg): the Gauss-Newton Jacobian is a forward
    # difference over 1e-2 rad, which scales float32 round-off of the descriptor by 100.
    assert np.abs(fast.poses[:, :3, 3] - ref.poses[:, :3, 3]).max() < 1e-5
    assert np.abs(fast.poses[:, :3, :3] - ref.poses[:, :3, :3]).max() < 1e-4
    assert np.abs(fast.losses - ref.losses).max() < 1e-5
    assert np.array_equal(again.poses, fast.poses)
    o_ref = ndf_optimize(small_model, P, Z[0], qp, n_starts=6, iters=12, cached=False)
    o_fast = ndf_optimize(small_model, P, Z[0], qp, n_starts=6, iters=12)
    assert np.abs(o_fast.poses - o_ref.poses).max() < 1e-5
