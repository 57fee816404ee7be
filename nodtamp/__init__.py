"""nodtamp: task and motion planning from a few demonstrations with neural object descriptors."""

from nodtamp.errors import NodTampError

# ``nodtamp.solve`` is the function (the user's entry point), not the module of the same name: importing
# the submodule binds the module as an attribute first, the name is then rebound to the function. The
# module only needs numpy at import time, so ``import nodtamp`` stays light.
from nodtamp.solve import Solution, Status, solve

__version__ = "0.1.0"

__all__ = ["NodTampError", "Solution", "Status", "__version__", "load_problem", "solve"]


def __getattr__(name: str):  # lazy: ``import nodtamp`` stays light
    if name == "load_problem":
        from nodtamp.planning.problem import load_problem

        return load_problem
    raise AttributeError(f"module 'nodtamp' has no attribute {name!r}")
