"""The planner's thread setting: checked input, and the same numbers with one thread or two."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from nodtamp.digest import clear_kept
from nodtamp.errors import NodTampError
from nodtamp.perception import coarse_register, register_local
from nodtamp.perception.lattice import lattice_nearest_sq
from nodtamp.threads import set_threads, threads


@pytest.fixture
def restore_threads():
    before_torch = torch.get_num_threads()
    yield
    set_threads(1)
    torch.set_num_threads(before_torch)
    clear_kept()


@pytest.mark.parametrize("bad", [0, -1, 1.5, "2", True])
def test_a_bad_thread_count_is_named(bad, restore_threads):
    with pytest.raises(NodTampError, match="threads"):
        set_threads(bad)
    assert threads() == 1


def test_set_threads_sets_torch_too(restore_threads):
    set_threads(2)
    assert threads() == 2 and torch.get_num_threads() == 2


def _cloud(seed: int, n: int = 600) -> np.ndarray:
    """A noisy box surface (metres), enough structure for a registration to lock onto."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1.0, 1.0, (n, 3))
    k = rng.integers(0, 3, n)
    p[np.arange(n), k] = np.sign(p[np.arange(n), k])
    return p * [0.04, 0.03, 0.05] + rng.normal(0.0, 0.0005, (n, 3))


def test_two_threads_give_the_numbers_of_one(restore_threads):
    """The lattice scan, the local ICP (its tree queries) and the coarse search, each run with one thread and
    then with two: equal bit for bit (each point's answer is computed alone)."""
    src = _cloud(0)
    c, s = np.cos(0.1), np.sin(0.1)
    tgt = _cloud(1) @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T + [0.006, -0.004, 0.002]
    axes = (np.arange(-0.01, 0.0101, 0.005),) * 3
    answers = []
    for n in (1, 2):
        set_threads(n)
        clear_kept()  # register_local keeps its answers by its inputs, not by the thread count
        answers.append((lattice_nearest_sq(src, tgt, axes, 0.005),
                        register_local(src, tgt, src.mean(0), 0.06, dof="se3"),
                        coarse_register(src, tgt, turns_deg=(0.0, 15.0, 30.0))))
    (lat1, icp1, coarse1), (lat2, icp2, coarse2) = answers
    assert np.isfinite(lat1).any()
    np.testing.assert_array_equal(lat1, lat2)
    assert icp1 is not None and icp2 is not None
    np.testing.assert_array_equal(icp1[0], icp2[0])
    assert icp1[1:] == icp2[1:]
    assert [c for c, _ in coarse1] == [c for c, _ in coarse2]
    for (_, T1), (_, T2) in zip(coarse1, coarse2):
        np.testing.assert_array_equal(T1, T2)
