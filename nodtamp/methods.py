"""Methods: the configurations of the solve pipeline compared in the paper, by name.

A :class:`Method` is the same pipeline with parts removed or replaced, for the paper's ablations and
baselines:

* ``reasoning`` (:class:`Reasoning`): ``"ucs"`` (ours: uniform-cost search over the demo bindings) or
  ``"random"`` (o-sr: one random demo per step);
* ``motion`` (:class:`Motion`): ``"rrt"`` (ours: RRT-Connect with collision checks) or ``"linear"``
  (o-mp: joint-space straight lines, unchecked);
* ``adaptation`` (:class:`Adaptation`): ``"trajectory"`` (ours, the whole skill trajectory by
  ndf-optimize), ``"key_pose"`` (ndf+: only the final pose adapted, reached by a straight approach) or
  ``"replay"`` (mimicgen+: demo poses replayed in the object frame estimated by registering the demo cloud
  to the observed one, no shape adaptation);
* ``corrections``: the adaptation steps outside the paper (``nodtamp.skills.Corrections``) on, or all off
  (``ours-paper``: the paper's method alone, everything else as ``ours``). ``ndf+`` runs with them off
  too: the paper's NDF+ is the field's key pose alone, and with the corrections on it inherited ours'
  registration steps.
* ``with_corrections``: for a method with the corrections off, the ones turned back on, to measure what
  one correction adds to the paper's method. By name: ``get_method("ours-paper+next_minimum")`` is
  ``ours-paper`` with the ``next_minimum`` correction (``METHOD+CORRECTION[+CORRECTION...]``).

The modes are string enums, so ``Method("x", motion="linear")`` and ``Method("x", motion=Motion.LINEAR)``
are the same method.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

from nodtamp.errors import UnknownNameError

__all__ = ["METHODS", "Adaptation", "Method", "Motion", "Reasoning", "get_method"]


class _Mode(str, enum.Enum):
    """A string-valued mode: equal to, hashed and printed as its value (``Motion.RRT == "rrt"``)."""

    def __str__(self) -> str:
        return str(self.value)

    def __format__(self, spec: str) -> str:
        return format(str(self.value), spec)


class Reasoning(_Mode):
    """How one demo per skeleton step is chosen."""

    UCS = "ucs"
    RANDOM = "random"


class Motion(_Mode):
    """How the arm gets from one skill to the next."""

    RRT = "rrt"
    LINEAR = "linear"


class Adaptation(_Mode):
    """How a demo skill is adapted to the observed objects (see ``nodtamp.skills.baselines``)."""

    TRAJECTORY = "trajectory"
    KEY_POSE = "key_pose"
    REPLAY = "replay"


@dataclass(frozen=True)
class Method:
    """A configuration of the pipeline (see the module docstring); modes given as strings are parsed into
    their enums."""

    name: str = "ours"
    reasoning: Reasoning = Reasoning.UCS
    motion: Motion = Motion.RRT
    adaptation: Adaptation = Adaptation.TRAJECTORY
    corrections: bool = True
    with_corrections: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "with_corrections", tuple(str(c) for c in self.with_corrections))
        for key, kind in (("reasoning", Reasoning), ("motion", Motion), ("adaptation", Adaptation)):
            value = getattr(self, key)
            try:
                object.__setattr__(self, key, kind(value))
            except ValueError:
                raise UnknownNameError(f"method {key}", value, [m.value for m in kind]) from None


METHODS: dict[str, Method] = {
    "ours": Method("ours"),
    "ours-paper": Method("ours-paper", corrections=False),
    "o-sr": Method("o-sr", reasoning=Reasoning.RANDOM),
    "o-mp": Method("o-mp", motion=Motion.LINEAR),
    "nsc": Method("nsc", reasoning=Reasoning.RANDOM, motion=Motion.LINEAR),
    "ndf+": Method("ndf+", adaptation=Adaptation.KEY_POSE, corrections=False),
    "mimicgen+": Method("mimicgen+", adaptation=Adaptation.REPLAY),
}


def get_method(name: str | Method) -> Method:
    """A method by name (a ``Method`` is returned as is), or ``METHOD+CORRECTION[+...]``: a method whose
    corrections are off with those turned on (see the module docstring). Raises UnknownNameError listing
    ``METHODS``, or the corrections' names."""
    if isinstance(name, Method):
        return name
    if name in METHODS:
        return METHODS[name]
    bases = [k for k in METHODS if name.startswith(k + "+") and not METHODS[k].corrections]
    if not bases:
        raise UnknownNameError("method", name, [*METHODS, "ours-paper+CORRECTION"])
    base = max(bases, key=len)
    extra = tuple(name[len(base) + 1 :].split("+"))
    from nodtamp.skills.corrections import Correction

    valid = [c.value for c in Correction]
    for c in extra:
        if c not in valid:
            raise UnknownNameError(f"correction added to method {base!r}", c, valid)
    return dataclasses.replace(METHODS[base], name=name, with_corrections=extra)
