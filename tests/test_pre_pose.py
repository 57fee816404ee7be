"""Pre-poses around adapted set-points (pure geometry, no simulator)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from nodtamp.geometry import make_pose
from nodtamp.planning.pre_pose import after_skill, demo_direction, line, pre_poses, retreat


def test_held_pre_poses_back_off_along_the_demo_motion_before_the_tcp_axis():
    """A frame stood up in its stand is held with a horizontal TCP axis: every pre-pose along the (vertical)
    insertion comes before the TCP-axis ones, and a noisy adapted first pose does not tilt the line."""
    R_side = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # TCP z along world +x
    demo_q = np.stack([make_pose(None, [0.6, 0.0, 0.2 - 0.001 * i]) for i in range(18)])
    adapted_q = demo_q.copy()
    adapted_q[:, :3, 3] += [0.1, 0.05, 0.0]
    adapted_q[0, :3, 3] += [0.004, 0.0, 0.0]  # the field's few mm on the first pose
    ee = np.stack([make_pose(R_side, T[:3, 3]) for T in adapted_q])
    a = SimpleNamespace(skill=SimpleNamespace(T_world_query=demo_q), T_world_query=adapted_q, T_world_ee=ee)
    d = demo_direction(a)
    np.testing.assert_allclose(d / np.linalg.norm(d), [0.0, 0.0, 1.0], atol=1e-9)
    pres = pre_poses(ee, 0.08, pick=False, direction=d)
    up = [np.allclose(T[:3, 3][:2], ee[0][:3, 3][:2]) for T in pres]
    n_up = up.index(False)
    assert n_up >= 5 and not any(up[n_up:])  # the TCP-axis back-offs are last
    assert all(T[2, 3] > ee[0][2, 3] for T in pres[:n_up])


def test_line_lift_and_retreat():
    T0 = make_pose(None, [0.5, 0.0, 0.3])
    T1 = make_pose(None, [0.5, 0.1, 0.3])
    poses = line(T0, T1)
    assert len(poses) == 10 and np.allclose(poses[-1], T1) and not np.allclose(poses[0], T0)
    # A length of whole steps gives that many set-points however its float rounds (0.05 m: 5, never 6).
    for dy in (0.05 * (1 - 1e-12), 0.05, 0.05 * (1 + 1e-12), 0.3 - 0.25):
        assert len(line(T0, make_pose(None, [0.5, dy, 0.3]))) == 5, dy
    assert len(line(T0, make_pose(None, [0.5, 0.0501, 0.3]))) == 6
    # After a pick the TCP goes straight up; after a top-down release (approach axis down) it goes up too.
    down = make_pose(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 0.1])
    assert np.allclose(after_skill(down, True, 0.12, 0.1)[:3, 3], [0.5, 0.0, 0.22])
    assert np.allclose(retreat(down, 0.1)[:3, 3], [0.5, 0.0, 0.2])
    side = make_pose(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), [0.5, 0.0, 0.1])
    assert np.allclose(after_skill(side, False, 0.12, 0.1)[:3, 3], [0.4, 0.0, 0.1])  # back along its z
