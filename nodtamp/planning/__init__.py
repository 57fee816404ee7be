"""Task planning: PDDL emission from skills, problems with scene specs, skeletons (unified-planning).

Importing this package is light (no torch, no PyBullet, no unified-planning until a planner or the
PDDL writer is used). Streams, the reasoner and motion planning live in their own modules.
"""

from __future__ import annotations

from nodtamp.planning.domain import (
    DEFAULT_SYMBOL_THRESHOLD,
    ConstraintSymbol,
    DomainSpec,
    Operator,
    SymbolicDomain,
    build_domain,
    emit_domain,
    load_domain,
    write_domain,
)
from nodtamp.planning.problem import Problem, SceneSpec, load_problem
from nodtamp.planning.skeleton import GroundAction, NoSkeletonError, Skeleton, SkeletonGenerator, explain_unreachable

__all__ = [
    "DEFAULT_SYMBOL_THRESHOLD",
    "ConstraintSymbol",
    "DomainSpec",
    "GroundAction",
    "NoSkeletonError",
    "Operator",
    "Problem",
    "SceneSpec",
    "Skeleton",
    "SkeletonGenerator",
    "SymbolicDomain",
    "build_domain",
    "emit_domain",
    "explain_unreachable",
    "load_domain",
    "load_problem",
    "write_domain",
]
