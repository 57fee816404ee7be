"""Adaptation variants for the paper's baselines, next to ours (``adapt_skill``, Algorithm 1).

* ``key_pose`` (NDF+): only the skill's final pose -- where the contact is made -- is adapted by
  ndf-optimize; the rest of the demo trajectory is dropped (the caller reaches the pose by motion planning
  and a straight approach).
* ``replay`` (MimicGen+): no shape adaptation. The object frame is estimated by registering the demo's
  recorded cloud of the skill's reference object (the picked object, or the receptacle) onto the observed
  cloud (ICP from several yaws), and the demo TCP poses are replayed in that frame.

Both see only the observed clouds, like ours.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping

import numpy as np

from nodtamp.errors import UnknownNameError
from nodtamp.perception import register_clouds
from nodtamp.skills.adaptation import (
    AdaptationError,
    AdaptedSkill,
    adapt_skill,
    bind_parameters,
    grasp_relation,
    observed_points,
)
from nodtamp.skills.modes import GRIPPER, HAND_OBJECT
from nodtamp.skills.skill import Skill

__all__ = ["ADAPTATIONS", "adapt_key_pose", "adapt_replay", "adapt_with"]

ADAPTATIONS = ("trajectory", "key_pose", "replay")


def adapt_key_pose(skill: Skill, clouds: Mapping, bindings=None, constraints=None, **kwargs) -> AdaptedSkill:
    """``adapt_skill`` on the skill cut down to its last pose (NDF+)."""
    last = slice(len(skill.traj) - 1, None)
    cut = dataclasses.replace(
        skill,
        traj=skill.traj[last],
        features=skill.features[last],
        T_world_query=None if skill.T_world_query is None else skill.T_world_query[last],
    )
    a = adapt_skill(cut, clouds, bindings, constraints, **kwargs)
    return dataclasses.replace(a, skill=skill)


def adapt_replay(skill: Skill, clouds: Mapping, bindings=None, constraints=None, rank: int = 0,
                 **_: object) -> AdaptedSkill:
    """Demo TCP poses moved by the registration of the demo cloud onto the observed one (MimicGen+).
    There is one answer: a ``rank`` above 0 raises AdaptationError."""
    if rank:
        raise AdaptationError(f"the replay of {skill.label!r} has one answer, no minimum of rank {rank}")
    t0 = time.perf_counter()
    b = bind_parameters(skill, bindings)
    ref = skill.target
    P_obs = observed_points(clouds, b[ref])
    T_obs_demo, _ = register_clouds(np.asarray(skill.clouds[ref].points, dtype=float), P_obs)
    poses = T_obs_demo @ skill.traj
    c_acc = {k: np.array(v, dtype=float) for k, v in (constraints or {}).items()}
    T_world_query = None
    if skill.mode == HAND_OBJECT:
        c_acc[(b[ref], GRIPPER)] = grasp_relation(poses[-1], P_obs)
    else:
        c_acc.pop((b[skill.params[0]], GRIPPER), None)
        # The held object's query frames move with the TCP poses (the grasp is assumed to be the demo's);
        # solve reads the skill's direction of motion from them.
        T_world_query = T_obs_demo @ skill.T_world_query
    return AdaptedSkill(skill, b, poses, np.zeros(len(poses)), c_acc, time.perf_counter() - t0, "replay",
                        T_world_query=T_world_query)


def adapt_with(kind: str, skill: Skill, clouds: Mapping, bindings=None, constraints=None, **kwargs) -> AdaptedSkill:
    """Dispatch on ``kind`` in ``ADAPTATIONS`` (``trajectory`` is ``adapt_skill``)."""
    fns = {"trajectory": adapt_skill, "key_pose": adapt_key_pose, "replay": adapt_replay}
    if kind not in fns:
        raise UnknownNameError("adaptation", kind, ADAPTATIONS)
    return fns[kind](skill, clouds, bindings, constraints, **kwargs)
