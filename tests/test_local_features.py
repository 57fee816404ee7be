"""Local NDF design: neighbour interpolation (continuity, weights), invariance, folded path, training."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from nodtamp.errors import InvalidInputError
from nodtamp.geometry import random_rotation
from nodtamp.ndf import NDFConfig, NDFModel, descriptor, gripper_query_points
from nodtamp.ndf.descriptor import DescriptorField
from nodtamp.ndf.local_features import gather_points, interpolation_weights
from nodtamp.ndf.training import TrainConfig, check_device, train
from nodtamp.ndf.weights import export_weights, read_weights
from nodtamp.shapes import get_family

SMALL = dict(latent_channels=8, encoder_channels=8, edge_channels=4, hidden=16, local_channels=4, local_k=4)


def _rot(seed: int) -> torch.Tensor:
    return torch.tensor(random_rotation(np.random.default_rng(seed)), dtype=torch.float32)


def _cloud(seed: int, n: int = 300) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, 3, generator=g) * torch.tensor([0.04, 0.03, 0.05])


def test_weights_are_a_partition_of_unity_over_the_nearest_points():
    pts = _cloud(0)[None] * 10
    q = _cloud(1, 50)[None] * 10
    idx, w = interpolation_weights(q, pts, 5)
    assert idx.shape == w.shape == (1, 50, 5)
    assert torch.allclose(w.sum(-1), torch.ones(1, 50), atol=1e-6)
    assert (w >= 0).all()
    d = torch.cdist(q, pts)[0]
    nearest = d.topk(5, largest=False).indices
    assert torch.equal(idx[0].sort(-1).values, nearest.sort(-1).values)


def test_interpolation_is_continuous_where_the_neighbour_set_changes():
    # Walk a query along a line; the interpolated value of a random per-point field must not jump even
    # where the k-nearest set changes (plain inverse-distance weights do jump there).
    pts = _cloud(2, 60)[None] * 10
    vals = torch.randn(1, 60, 1, generator=torch.Generator().manual_seed(3))
    t = torch.linspace(0, 1, 4001)[:, None]
    q = (torch.tensor([-1.0, -0.5, 0.2]) * (1 - t) + torch.tensor([1.0, 0.6, -0.3]) * t)[None]
    idx, w = interpolation_weights(q, pts, 4)
    f = (w[..., None] * gather_points(vals, idx)).sum(2)[0, :, 0]
    changes = (idx[0, 1:].sort(-1).values != idx[0, :-1].sort(-1).values).any(-1)
    assert changes.sum() > 3  # the walk does cross neighbour-set boundaries
    assert (f[1:] - f[:-1]).abs().max() < 0.05


def test_gather_points_with_one_cloud_or_one_per_batch():
    vals = torch.arange(2 * 5 * 3, dtype=torch.float32).reshape(2, 5, 3)
    idx = torch.tensor([[[0, 4]], [[1, 2]]])
    out = gather_points(vals, idx)
    assert torch.equal(out[1, 0, 1], vals[1, 2])
    assert torch.equal(gather_points(vals[:1], idx)[1, 0, 1], vals[0, 2])


@pytest.mark.parametrize("frame,invariants", [("latent", "frame"), ("pca", "frame"), ("latent", "free")])
def test_local_design_descriptor_is_se3_invariant_and_the_folded_path_matches(frame, invariants):
    torch.manual_seed(0)
    model = NDFModel(NDFConfig(frame=frame, local_invariants=invariants, **SMALL)).eval()
    assert model.cfg.design == ("local" if invariants == "frame" else "local-free")
    cloud, q = _cloud(4), _cloud(5, 80) * 1.5
    R, t = _rot(6), torch.tensor([0.3, -0.1, 0.2])
    with torch.no_grad():
        enc = model.encode(cloud)
        d0 = model.point_descriptors(enc, q)
        d1 = model.point_descriptors(model.encode(cloud @ R.T + t), q @ R.T + t)
        folded = model.context_descriptors(model.decoder_context(enc), q[None].expand(3, -1, -1))
    assert (d0 - d1).abs().max() < 1e-3
    assert (folded - d0).abs().max() < 1e-5


def test_local_descriptor_field_is_differentiable_in_the_pose():
    torch.manual_seed(1)
    model = NDFModel(NDFConfig(**SMALL)).eval()
    field = DescriptorField.build(model, _cloud(7).numpy(), gripper_query_points()[:20])
    T = torch.eye(4).repeat(2, 1, 1)
    T[:, :3, 3] = torch.tensor([0.01, 0.0, 0.06])
    T.requires_grad_(True)
    field(T).sum().backward()
    assert torch.isfinite(T.grad).all() and T.grad.abs().sum() > 0


def test_local_training_resumes_and_exported_weights_reload(tmp_path):
    mugs = get_family("mug").train_instances()[:2]
    cfg = TrainConfig(category="mug", steps=2, batch_size=2, cloud_points=64, query_points=64,
                      surface_samples=512, views_per_instance=2, checkpoint_every=1, model=NDFConfig(**SMALL))
    model = train(cfg, tmp_path, instances=mugs, progress=False)
    cfg3 = dataclasses.replace(cfg, steps=3)
    model = train(cfg3, tmp_path, instances=mugs, progress=False)
    path = export_weights(model, cfg3, tmp_path, out_dir=tmp_path / "weights")
    back = read_weights(path, "mug")
    assert back.cfg.design == "local"
    pts, T = _cloud(8).numpy(), np.eye(4)
    qp = gripper_query_points()[:10]
    reloaded, trained = back.state_dict(), model.state_dict()
    assert reloaded.keys() == trained.keys() and all(torch.equal(reloaded[k], trained[k]) for k in trained)
    # The same weights; float32 sums in another order (threads under load) differ by about 1e-6.
    assert np.allclose(descriptor(back, pts, T, qp), descriptor(model, pts, T, qp), atol=1e-5)
    glob = dataclasses.replace(cfg3, steps=4, model=NDFConfig(**{**SMALL, "local_channels": 0}))
    with pytest.raises(InvalidInputError, match="local_channels"):
        train(glob, tmp_path, instances=mugs, progress=False)


def test_bad_design_and_device_settings_are_named():
    with pytest.raises(InvalidInputError, match="local_channels"):
        NDFConfig(local_channels=-1)
    with pytest.raises(InvalidInputError, match="local_invariants"):
        NDFConfig(local_channels=4, local_invariants="frames")
    with pytest.raises(InvalidInputError, match="device"):
        check_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(InvalidInputError, match="no CUDA"):
            check_device("cuda")
