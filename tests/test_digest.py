"""Digests of inputs and the kept answers of pure functions."""

from __future__ import annotations

import numpy as np
import torch

from nodtamp.digest import clear_kept, digest, kept


def test_digest_tells_inputs_apart_and_knows_equal_ones():
    a = np.arange(6.0).reshape(2, 3)
    assert digest(a, "x", 1) == digest(a.copy(), "x", 1)
    assert digest(a) == digest(torch.tensor(a))  # a tensor digests as its array
    assert digest(a) != digest(a.reshape(3, 2))  # the shape counts
    assert digest(a) != digest(a.astype(np.float32))  # and the dtype
    assert digest("ab", "c") != digest("a", "bc")  # parts are kept apart
    b = a.copy()
    b[1, 2] = np.nextafter(b[1, 2], 10.0)
    assert digest(a) != digest(b)  # one bit


def test_kept_computes_once_per_input_and_hands_out_copies():
    calls = []

    @kept(2)
    def doubled(x, *, scale=2.0):
        calls.append(1)
        return {"y": np.asarray(x) * scale}

    x = np.array([1.0, 2.0])
    first = doubled(x)
    first["y"][:] = -1.0  # the caller's own copy
    np.testing.assert_array_equal(doubled(x)["y"], [2.0, 4.0])
    assert len(calls) == 1
    doubled(x, scale=3.0)
    doubled(x + 1)  # a third answer: the least recently used (x, scale=2) is dropped
    doubled(x)
    assert len(calls) == 4 and len(doubled.cache) == 2
    clear_kept()
    doubled(x)
    assert len(calls) == 5


def test_kept_does_not_keep_an_exception():
    calls = []

    @kept(4)
    def fails(x):
        calls.append(x)
        raise ValueError(x)

    for _ in range(2):
        try:
            fails(1)
        except ValueError:
            pass
    assert calls == [1, 1] and not fails.cache
