"""How the external planners are run: the hash seed their translator subprocess inherits, and Fast
Downward with its translator output in the engine's own temporary directory (see
:mod:`nodtamp.planning.skeleton` for why both)."""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Iterator

__all__ = ["PLANNER_HASH_SEED", "fast_downward_class", "fixed_hash_seed"]

PLANNER_HASH_SEED = "0"


@contextlib.contextmanager
def fixed_hash_seed() -> Iterator[None]:
    """Planner subprocesses started inside inherit ``PYTHONHASHSEED``; the caller's value comes back after."""
    old = os.environ.get("PYTHONHASHSEED")
    os.environ["PYTHONHASHSEED"] = PLANNER_HASH_SEED
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("PYTHONHASHSEED", None)
        else:
            os.environ["PYTHONHASHSEED"] = old


@functools.cache
def fast_downward_class() -> type:
    """up-fast-downward's lama-first engine with the translator output beside the plan file (in the
    engine's private temporary directory) instead of ``./output.sas``."""
    from up_fast_downward import FastDownwardPDDLPlanner

    class _FastDownward(FastDownwardPDDLPlanner):  # type: ignore[misc, valid-type]
        def _base_cmd(self, plan_filename: str) -> list[str]:
            cmd = list(super()._base_cmd(plan_filename))
            sas = os.path.join(os.path.dirname(plan_filename), "output.sas")
            return [*cmd[:2], "--sas-file", sas, *cmd[2:]]

    return _FastDownward
