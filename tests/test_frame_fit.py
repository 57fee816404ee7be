"""The latent frame settled on each cloud by the field's own reconstruction (``NDFConfig.frame_fit``)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from nodtamp.errors import InvalidInputError
from nodtamp.ndf import NDFConfig, NDFModel, load_model
from nodtamp.ndf.frame_fit import fit_spin, spin_costs, turn_about_first_axis


@pytest.fixture(scope="module")
def spin_model() -> NDFModel:
    torch.manual_seed(0)
    return NDFModel(NDFConfig(latent_channels=16, encoder_channels=16, edge_channels=8, hidden=32,
                              frame_fit="spin")).eval()


def _angle_deg(R: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def test_an_unknown_frame_fit_is_refused_with_the_choices():
    with pytest.raises(InvalidInputError, match="frame_fit.*none.*spin"):
        NDFConfig(frame_fit="twist")


def test_the_settled_frame_still_moves_with_the_cloud(spin_model):
    rng = np.random.default_rng(0)
    P = torch.as_tensor(rng.normal(scale=0.04, size=(400, 3)) * [1.0, 0.6, 1.5], dtype=torch.float32)
    R = torch.as_tensor(Rotation.random(random_state=3).as_matrix(), dtype=torch.float32)
    t = torch.tensor([0.3, -0.2, 0.1])
    a, b = spin_model.encode(P), spin_model.encode(P @ R.T + t)
    assert a.turn is not None and b.turn is not None
    assert torch.allclose(R @ spin_model.decoder_frame(a)[0], spin_model.decoder_frame(b)[0], atol=1e-4)
    q = torch.as_tensor(rng.normal(scale=0.05, size=(60, 3)), dtype=torch.float32)
    za, zb = spin_model.point_descriptors(a, q), spin_model.point_descriptors(b, q @ R.T + t)
    assert (za - zb).abs().max() < 1e-4


def test_the_fit_returns_the_turn_of_least_reconstruction_error(spin_model):
    rng = np.random.default_rng(1)
    P = torch.as_tensor(rng.normal(scale=0.04, size=(300, 3)), dtype=torch.float32)
    spin_model.train()
    try:
        raw = spin_model.encode(P)  # training never fits the frame
    finally:
        spin_model.eval()
    assert raw.turn is None
    turn = fit_spin(spin_model.signed_distance, raw, P)
    fine = torch.linspace(0.0, 2 * np.pi, 721)[:-1]
    costs = spin_costs(spin_model.signed_distance, raw, P[None], fine)[0]
    chosen = float(spin_costs(spin_model.signed_distance, replace(raw, turn=turn), P[None], torch.zeros(1))[0, 0])
    # Near the finest scan's best: the grid and its parabola, not an exhaustive search.
    assert chosen <= float(costs.min()) + 0.1 * float(costs.max() - costs.min())
    # The turn is about the first axis only.
    assert torch.allclose(turn[0, :, 0], torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)


def test_turns_about_the_first_axis_are_rotations():
    R = turn_about_first_axis(torch.tensor([0.0, 0.7, -2.0], dtype=torch.float64))
    eye = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    assert torch.allclose(R @ R.transpose(1, 2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(3, dtype=torch.float64))
    assert _angle_deg(R[1].numpy()) == pytest.approx(np.degrees(0.7))


@pytest.mark.parametrize(("category", "task_name", "demo_file", "seeds"), [
    ("mug", "MugPicking", "mug_handle_cabinet.npz", (2, 5)),
    # The frame lies flat: its latent frame alone read these two upside down (turned 155-180 deg about the
    # first axis), and the full SE(3) search then grasped the peg from under the table.
    ("frame", "ToolHang", "frame_stand.npz", (201, 210)),
])
def test_the_shipped_fields_settle_perceived_test_objects_frames_as_the_demos(category, task_name, demo_file, seeds):
    """On perceived test objects whose latent frame alone turned far from the demo's, the settled frames
    agree with the demo's (object frames from the scenes' ground truth, to judge only)."""
    from nodtamp.bench.paths import DEMO_DIR
    from nodtamp.perception import segment_point_clouds
    from nodtamp.skills import read_demo
    from nodtamp.tasks import get_task

    model = load_model(category)
    assert model.cfg.frame_fit == "spin"

    def frame_in_object(points, R_world_obj):
        with torch.no_grad():
            enc = model.encode(torch.as_tensor(np.array(points), dtype=torch.float32))
        return R_world_obj.T @ model.decoder_frame(enc)[0].double().numpy()

    demo = read_demo(DEMO_DIR / demo_file)
    placed = next(o for o in demo.scene["objects"] if o["name"] == category)
    F_demo = frame_in_object(demo.clouds[category].points, Rotation.from_quat(placed["quat_xyzw"]).as_matrix())
    task = get_task(task_name)
    for seed in seeds:
        scene = task.make_scene(seed, split="test")
        with task.make_backend(scene) as b:
            cloud = segment_point_clouds(b.observe(), 2000, rng=seed)[category].points
            F = frame_in_object(cloud, b.world.get_pose(category)[:3, :3])
        assert _angle_deg(F_demo.T @ F) < 15.0, seed
