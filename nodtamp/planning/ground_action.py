"""Skeleton records: one grounded operator (:class:`GroundAction`) and an ordered sequence of them
(:class:`Skeleton`), as the task planner returns them (:mod:`nodtamp.planning.skeleton`)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from nodtamp.planning.problem import Atom

__all__ = ["GroundAction", "Skeleton"]


@dataclass(frozen=True)
class GroundAction:
    """One skeleton step: ``operator`` (PDDL name, ``insert-mug-cabinet``), ``skill`` (skill type,
    ``insert``), ``objects`` (in skill-param order: ``("mug_0", "cabinet")``) and ``symbols`` (the
    constraint symbols bound to its symbol parameters: ``("g_mug_0",)``).

    ``str(action)`` is the skill type and the objects: ``insert mug_0 cabinet``."""

    operator: str
    skill: str
    objects: tuple[str, ...]
    symbols: tuple[str, ...] = ()

    def __str__(self) -> str:
        return " ".join((self.skill, *self.objects))

    @property
    def pddl(self) -> str:
        """``(insert-mug-cabinet mug_0 cabinet g_mug_0)``."""
        return "(" + " ".join((self.operator, *self.objects, *self.symbols)) + ")"

    @property
    def blocked_atom(self) -> Atom:
        return (f"blocked-{self.operator}", *self.objects, *self.symbols)


@dataclass(frozen=True)
class Skeleton:
    """An ordered sequence of grounded operators (one per skill to execute)."""

    actions: tuple[GroundAction, ...]

    def __len__(self) -> int:
        return len(self.actions)

    def __iter__(self) -> Iterator[GroundAction]:
        return iter(self.actions)

    def __getitem__(self, i: int) -> GroundAction:
        return self.actions[i]

    def __str__(self) -> str:
        return "\n".join(str(a) for a in self.actions)

    def contains(self, action: GroundAction) -> bool:
        return action in self.actions
