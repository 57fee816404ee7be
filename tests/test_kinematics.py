"""nodtamp.sim.kinematics: the IK's rule for dropping stalled starts, its compiled loop against the reference."""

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


def test_the_compiled_loop_gives_the_reference_answers():
    """The numba DLS against the numpy batch: reachable targets, targets beyond reach, starts at the joint
    limits (the active set locks joints), a single start (as ``ik_local``) and no iterations at all."""
    kin = PandaKinematics()
    rng = np.random.default_rng(5)
    q_true = rng.uniform(kin.lower, kin.upper, size=(12, 7))
    targets = kin.fk(q_true)
    targets[8:, :3, 3] *= 1.6  # out of reach: the starts stall
    for T in targets:
        q0 = np.concatenate([rng.uniform(kin.lower, kin.upper, size=(6, 7)), kin.lower[None], kin.upper[None]])
        for starts, iters in ((q0, 150), (q0[:1], 30), (q0, 0)):
            fast = kin._dls(T, starts, iters, 1e-4, 1e-3)
            ref = kin._dls(T, starts, iters, 1e-4, 1e-3, reference=True)
            ok_fast, ok_ref = ((r[1] <= 1e-4) & (r[2] <= 1e-3) for r in (fast, ref))
            assert np.array_equal(ok_fast, ok_ref) and np.array_equal(np.isinf(fast[1]), np.isinf(ref[1]))
            # The converged starts end where the reference's do (the stalled ones too, to round-off here; a
            # start that wanders without converging may amplify round-off, so it is not compared).
            np.testing.assert_allclose(fast[0][ok_ref], ref[0][ok_ref], atol=1e-6)
    assert kin.ik(targets[0]).success and not kin.ik(targets[-1]).success
