"""Digests of a computation's inputs, and caches of pure functions keyed by them (the same inputs, the same
answer, computed once)."""

from __future__ import annotations

import copy
import functools
import hashlib
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

__all__ = ["clear_kept", "digest", "kept"]

F = TypeVar("F", bound=Callable[..., Any])
_KEPT: list[OrderedDict] = []  # every cache made by kept(), for clear_kept()


def digest(*parts: object) -> bytes:
    """A 16-byte digest of ``parts``: arrays (numpy, or torch tensors) by dtype, shape and bytes, anything
    else by ``repr``; parts are kept apart, so ``("ab", "c")`` and ``("a", "bc")`` differ."""
    h = hashlib.blake2b(digest_size=16)
    for part in parts:
        if hasattr(part, "detach"):  # a torch tensor, without importing torch here
            part = part.detach().cpu().numpy()
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(part).encode())
        h.update(b"|")
    return h.digest()


def kept(size: int) -> Callable[[F], F]:
    """Decorator: the last ``size`` answers of a pure function kept by the :func:`digest` of its arguments
    (positional, then keyword by name; arguments must be arrays or have a ``repr`` that says what they
    are). Every call gets its own deep copy of the answer, so a caller may change it. An exception is not
    kept. :func:`clear_kept` forgets the answers of every such function (for timings)."""

    def wrap(fn: F) -> F:
        cache: OrderedDict[bytes, Any] = OrderedDict()
        _KEPT.append(cache)

        @functools.wraps(fn)
        def cached(*args: Any, **kwargs: Any) -> Any:
            key = digest(*args, *(x for k in sorted(kwargs) for x in (k, kwargs[k])))
            if key in cache:
                cache.move_to_end(key)
            else:
                cache[key] = fn(*args, **kwargs)
                while len(cache) > size:
                    cache.popitem(last=False)
            return copy.deepcopy(cache[key])

        cached.cache = cache  # type: ignore[attr-defined]
        return cached  # type: ignore[return-value]

    return wrap


def clear_kept() -> None:
    """Forget the kept answers of every function decorated with :func:`kept`."""
    for cache in _KEPT:
        cache.clear()
