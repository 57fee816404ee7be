"""nodtamp: task and motion planning from a few demonstrations with neural object descriptors.

``nodtamp.solve(problem)`` plans a problem in its simulated scene: it is :func:`nodtamp.solve.solve` with
the built-in PyBullet scenes as the default backend (``nodtamp.tasks.make_backend``). The planner itself
never imports the simulated world; pass ``backend=`` (or ``backend_factory=``) to plan in another one.
"""

from __future__ import annotations

from typing import Any

# The module ``nodtamp.solve`` is imported first, so the function below then takes its name as an attribute of
# the package (``import nodtamp.solve`` later finds the module in ``sys.modules`` and leaves the name alone).
import nodtamp.solve as _solve_module
from nodtamp.errors import NodTampError
from nodtamp.plan import Solution, Status

__version__ = "0.1.0"

__all__ = ["NodTampError", "Solution", "Status", "__version__", "load_problem", "solve"]


def solve(problem: Any, **kwargs: Any) -> Solution:
    """Plan ``problem`` (a ``Problem`` or the path of its PDDL file); keyword arguments as
    :func:`nodtamp.solve.solve`. Without ``backend`` / ``backend_factory`` the problem's simulated scene
    for ``seed`` is built (``nodtamp.tasks.make_backend``)."""
    if kwargs.get("backend") is None and kwargs.get("backend_factory") is None:
        from nodtamp.tasks import make_backend

        kwargs["backend_factory"] = make_backend
    return _solve_module.solve(problem, **kwargs)


def __getattr__(name: str):  # lazy: ``import nodtamp`` stays light
    if name == "load_problem":
        from nodtamp.planning.problem import load_problem

        return load_problem
    raise AttributeError(f"module 'nodtamp' has no attribute {name!r}")
