"""The family base class: random samples of one category plus fixed train / held-out test splits."""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from nodtamp.shapes.base import ShapeInstance


class Family(ABC):
    """A procedural family of one category: random samples plus fixed train / held-out test splits.

    Splits are deterministic (fixed seeds); ``train_instances()[0]`` is the demo instance.
    """

    category: ClassVar[str] = ""
    n_train: ClassVar[int] = 24
    n_test: ClassVar[int] = 9
    train_seed: ClassVar[int] = 0
    test_seed: ClassVar[int] = 1

    @abstractmethod
    def sample(self, rng: np.random.Generator, name: str | None = None) -> ShapeInstance:
        """A random instance drawn with ``rng``."""

    @abstractmethod
    def demo_instance(self) -> ShapeInstance:
        """The fixed, mid-sized instance used for demonstrations."""

    def train_instances(self) -> list[ShapeInstance]:
        """``n_train`` fixed instances; element 0 is the demo instance."""
        return list(self._train)

    def more_train_instances(self, n: int) -> list[ShapeInstance]:
        """``n`` training instances (``n`` >= ``n_train``): the ``n_train`` fixed ones, then further draws
        from their own stream, each kept only where it is held out from every test instance (the rule of
        :meth:`_is_held_out`), so the test split stays unseen however many shapes a field trains on."""
        n = int(n)
        if n < self.n_train:
            raise ValueError(f"{n} training instances: at least the {self.n_train} fixed ones")
        out, test = self.train_instances(), self.test_instances()
        rng = np.random.default_rng([self.train_seed, 1])
        for _ in range(1000 * n):
            if len(out) == n:
                break
            candidate = self.sample(rng, name=f"{self.category}_train_{len(out):02d}")
            if self._is_held_out(candidate, test):
                out.append(candidate)
        if len(out) != n:  # only reachable if the sampling ranges are edited inconsistently
            raise RuntimeError(f"could not draw {n} {self.category} training instances held out from the test split")
        return out

    def test_instances(self) -> list[ShapeInstance]:
        """``n_test`` fixed held-out instances, each different from every training instance."""
        return list(self._test)

    # --- split construction (override ``_is_held_out`` or the builders for stricter rules) ---------------

    @functools.cached_property
    def _train(self) -> tuple[ShapeInstance, ...]:
        return tuple(self._build_train())

    @functools.cached_property
    def _test(self) -> tuple[ShapeInstance, ...]:
        return tuple(self._build_test())

    def _build_train(self) -> list[ShapeInstance]:
        rng = np.random.default_rng(self.train_seed)
        demo = self.demo_instance()
        return [demo] + [
            self.sample(rng, name=f"{self.category}_train_{i:02d}") for i in range(1, self.n_train)
        ]

    def _build_test(self) -> list[ShapeInstance]:
        rng = np.random.default_rng(self.test_seed)
        train = self.train_instances()
        test: list[ShapeInstance] = []
        for _ in range(1000 * self.n_test):
            if len(test) == self.n_test:
                break
            candidate = self.sample(rng, name=f"{self.category}_test_{len(test):02d}")
            if self._is_held_out(candidate, train):
                test.append(candidate)
        if len(test) != self.n_test:  # only reachable if the sampling ranges are edited inconsistently
            raise RuntimeError(f"could not draw {self.n_test} held-out {self.category} instances")
        return test

    def _is_held_out(self, candidate: ShapeInstance, train: list[ShapeInstance]) -> bool:
        """Default rule: some parameter differs by >= 5 % from each training instance."""
        return all(relative_difference(candidate, other) >= 0.05 for other in train)


def relative_difference(a: ShapeInstance, b: ShapeInstance, keys: tuple[str, ...] | None = None) -> float:
    """Largest relative difference |a - b| / max(|a|, |b|) over the parameters ``keys`` (default: all)."""
    pa, pb = a.params(), b.params()
    keys = tuple(pa) if keys is None else keys
    return max(abs(pa[k] - pb[k]) / max(abs(pa[k]), abs(pb[k]), 1e-12) for k in keys)
