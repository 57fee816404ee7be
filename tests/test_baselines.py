"""Baseline adaptations (NDF+ key pose, MimicGen+ replay) on the shipped skills."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from nodtamp.geometry import axis_angle_to_matrix, invert_pose, make_pose, pose_distance
from nodtamp.perception import PointCloud
from nodtamp.planning.problem import load_problem
from nodtamp.skills import SkillLibrary
from nodtamp.skills.baselines import adapt_replay

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def skills():
    problem = load_problem(ROOT / "problems" / "tool_hang.pddl")
    return {s.label: s for s in SkillLibrary.from_domain(problem.domain_dir).skills}


def _moved(cloud: PointCloud, T: np.ndarray) -> PointCloud:
    pts = np.asarray(cloud.points, dtype=float) @ T[:3, :3].T + T[:3, 3]
    return PointCloud(cloud.name, cloud.category, pts.astype(np.float32))


@pytest.mark.parametrize("label", ["frame_stand_insert", "frame_pick"])
def test_replay_moves_the_demo_by_the_registration_of_its_reference_object(skills, label):
    """The demo scene turned and shifted: the replayed TCP poses, and for an object-object skill the held
    object's query frames too (solve takes the direction of motion from them), move with it."""
    skill = skills[label]
    g = make_pose(axis_angle_to_matrix(np.array([0.0, 0.0, 0.5])), np.array([0.06, -0.04, 0.0]))
    clouds = {name: _moved(c, g) for name, c in skill.clouds.items()}
    a = adapt_replay(skill, clouds)
    T_reg = a.T_world_ee[0] @ invert_pose(skill.traj[0])  # the registration the replay applied
    np.testing.assert_allclose(a.T_world_ee, T_reg @ skill.traj, atol=1e-9)  # one rigid move for every pose
    # The stand is nearly round about its post, so its registration may turn about it; the frame's is exact.
    dt, dR = pose_distance(T_reg, g)
    tol_m, tol_rad = (0.03, np.radians(10.0)) if label == "frame_stand_insert" else (2e-3, 0.01)
    assert dt < tol_m and dR < tol_rad, (dt, np.degrees(dR))
    if skill.T_world_query is None:
        assert a.T_world_query is None
    else:
        np.testing.assert_allclose(a.T_world_query, T_reg @ skill.T_world_query, atol=1e-9)
