"""nodtamp.sim.kinematics: the IK's rule for dropping stalled starts."""

from __future__ import annotations

import numpy as np

from nodtamp.sim import kinematics
from nodtamp.sim.kinematics import PandaKinematics


def test_dropping_stalled_starts_keeps_every_reachable_target(monkeypatch):
    kin = PandaKinematics()
    rng = np.random.default_rng(3)
    q_true = rng.uniform(kin.lower, kin.upper, size=(25, 7))
    targets = kin.fk(q_true)
    far = targets[:5].copy()
    far[:, :3, 3] *= 1.7  # mostly out of reach
    poses = np.concatenate([targets, far])
    with_rule = [kin.ik(T).success for T in poses]
    monkeypatch.setattr(kinematics, "_STALL_WINDOW", 10**6)
    without_rule = [kin.ik(T).success for T in poses]
    assert with_rule == without_rule
    assert all(with_rule[:25])
