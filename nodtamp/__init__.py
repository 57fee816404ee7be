"""nodtamp: task and motion planning from a few demonstrations with neural object descriptors."""

from nodtamp.errors import NodTampError

__version__ = "0.1.0"

__all__ = ["NodTampError", "__version__", "load_problem"]


def __getattr__(name: str):  # lazy: ``import nodtamp`` stays light
    if name == "load_problem":
        from nodtamp.planning.problem import load_problem

        return load_problem
    raise AttributeError(f"module 'nodtamp' has no attribute {name!r}")
