"""Task planning: PDDL emission from skills, problems with scene specs, skeletons (unified-planning).

Importing this package is light (no torch, no PyBullet, no unified-planning until a planner or the
PDDL writer is used). Streams, the reasoner and motion planning live in their own modules.
"""

from __future__ import annotations

from nodtamp.planning.domain import ConstraintSymbol, Operator, SymbolicDomain, load_domain
from nodtamp.planning.domain_spec import DomainSpec
from nodtamp.planning.emit import DEFAULT_SYMBOL_THRESHOLD, build_domain, emit_domain, write_domain
from nodtamp.planning.problem import Problem, load_problem
from nodtamp.planning.reachability import explain_unreachable
from nodtamp.planning.scene_spec import SceneSpec
from nodtamp.planning.skeleton import GroundAction, NoSkeletonError, Skeleton, SkeletonGenerator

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
