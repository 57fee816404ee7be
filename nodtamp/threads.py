"""How many CPU threads the planner's compiled and tree-search loops may use, beside torch's.

torch has its own setting (``torch.set_num_threads``); the point-cloud registration's k-d tree queries
(scipy ``cKDTree.query(workers=...)``) and its compiled lattice scan (numba) read :func:`threads` here.
:func:`set_threads` sets all three together. The default is 1: trials are run side by side, one per core
(``nodtamp eval --workers``), and a second thread per trial would only make them fight for the cores.
Every loop that reads it gives the same numbers with any count (each point's answer is computed alone).
"""

from __future__ import annotations

from nodtamp.errors import InvalidInputError

__all__ = ["set_threads", "threads"]

_THREADS = 1


def threads() -> int:
    """The thread count set by :func:`set_threads` (1 until then)."""
    return _THREADS


def set_threads(n: int) -> None:
    """Let torch, the k-d tree queries and the compiled loops use ``n`` >= 1 CPU threads."""
    global _THREADS
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InvalidInputError("threads", n, "an integer >= 1")
    import torch

    torch.set_num_threads(n)
    _THREADS = n
