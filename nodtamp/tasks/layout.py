"""Layout rejection tallies: which check rejected each drawn layout, and which objects it was about.

``Task.make_scene`` draws layouts by rejection. While it draws, a :class:`LayoutTally` is the current one
(a context variable): the footprint test of the sampler records the object that overlapped, and the two
check primitives every task's feasibility test is built from -- ``reachable`` (IK, kind ``reach``) and
``hand_clear_of_box`` (the demonstrated approach clear of a fixture, kind ``approach``) -- record their
failures with the name of the check that called them (e.g. ``mug_grasps_reachable``). The placements a
feasibility test reads go through :class:`TrackedPlacements`, so a failure is attributed to the objects
whose poses were read since the previous check call. The first failure of a rejected layout is the
check that rejected it (the tasks' tests stop at the first failing check); a layout rejected with no
recorded failure counts as ``other``. Tallying never draws from the layout generator, so the layouts of
every seed are the ones drawn without it.

:class:`LayoutFilter` says which checks may reject a layout: all of them (the benchmarks' layouts) or
only the footprints and the robot's reach (``REACH``), which waives the demonstrated-approach check so
that a report can show what that designer's filter is worth. ``with filtering(LayoutFilter.REACH):``
makes it the current one while scenes are drawn.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Iterator, Mapping
from contextvars import ContextVar
from enum import Enum
from typing import Any

from nodtamp.errors import LayoutError, UnknownNameError

__all__ = [
    "CHECK_KINDS", "LayoutFilter", "LayoutTally", "TrackedPlacements", "checks_approach", "current_filter",
    "filtering", "note_check", "tallying",
]

#: The kinds of rejection, in the order reports list them.
CHECK_KINDS = ("footprint", "reach", "approach", "other")

_CURRENT: ContextVar[LayoutTally | None] = ContextVar("nodtamp_layout_tally", default=None)


class LayoutFilter(str, Enum):
    """Which checks may reject a drawn layout."""

    ALL = "all"  #: footprints, reach and the demonstrated approach (the benchmarks' layouts)
    REACH = "reach"  #: footprints and the robot's reach only: a demo approach into a fixture is kept


_FILTER: ContextVar[LayoutFilter] = ContextVar("nodtamp_layout_filter", default=LayoutFilter.ALL)


class filtering:  # noqa: N801 -- used as a context manager, like contextlib's
    """``with filtering(LayoutFilter.REACH):`` draws scenes under that filter (a name is accepted too)."""

    def __init__(self, which: LayoutFilter | str) -> None:
        try:
            self.which = LayoutFilter(which)
        except ValueError:
            raise UnknownNameError("layout filter", str(which), [f.value for f in LayoutFilter]) from None

    def __enter__(self) -> LayoutFilter:
        self._token = _FILTER.set(self.which)
        return self.which

    def __exit__(self, *exc: object) -> None:
        _FILTER.reset(self._token)


def current_filter() -> LayoutFilter:
    """The filter scenes are drawn under now (default ``ALL``)."""
    return _FILTER.get()


def checks_approach() -> bool:
    """Whether the current filter lets the demonstrated-approach check reject a layout."""
    return _FILTER.get() is LayoutFilter.ALL


class LayoutTally:
    """Rejections while drawing one scene: per check kind, and per object and check (mutable; one per
    ``make_scene`` call)."""

    def __init__(self) -> None:
        self.tries = 0
        self.kinds: Counter[str] = Counter({k: 0 for k in CHECK_KINDS})
        self.objects: dict[str, Counter[str]] = {}
        self._failures: list[tuple[str, str, tuple[str, ...]]] = []
        self._recent: list[str] = []
        self._read: list[str] = []

    # ------------------------------------------------------------------------------- while drawing

    def begin(self) -> None:
        """A new layout is drawn."""
        self.tries += 1
        self._failures, self._recent, self._read = [], [], []

    def footprint(self, name: str, overlapped: str) -> None:
        """The layout is rejected: ``name``'s footprint overlaps the already placed ``overlapped``."""
        self._count("footprint", f"footprint (overlaps {overlapped})", (name,))

    def read(self, name: str) -> None:
        self._recent.append(name)
        self._read.append(name)

    def check(self, kind: str, check: str, ok: bool) -> None:
        """A check primitive ran; on failure remember it against the objects read since the last one."""
        if not ok:
            about = tuple(dict.fromkeys(self._recent or self._read))
            self._failures.append((kind, check, about))
        self._recent = []

    def rejected(self) -> None:
        """The feasibility test rejected the layout: count its first failing check (or ``other``)."""
        if self._failures:
            self._count(*self._failures[0])
        else:
            self._count("other", "task check", tuple(dict.fromkeys(self._read)))

    def _count(self, kind: str, check: str, about: tuple[str, ...]) -> None:
        self.kinds[kind] += 1
        for name in about:
            self.objects.setdefault(name, Counter())[check] += 1

    # ------------------------------------------------------------------------------- afterwards

    def summary(self) -> dict[str, int]:
        """``{"tries": layouts drawn, <kind>: layouts that kind rejected, ...}`` (the scene meta's
        ``layout_rejections``)."""
        return {"tries": self.tries, **{k: int(self.kinds[k]) for k in CHECK_KINDS}}

    def by_object(self) -> dict[str, dict[str, int]]:
        """Object -> check -> rejections attributed to it, objects with the most first."""
        ranked = sorted(self.objects.items(), key=lambda kv: (-sum(kv[1].values()), kv[0]))
        return {name: dict(c.most_common()) for name, c in ranked}

    def error(self, scene: str, seed: int, hint: str, most: int = 4) -> LayoutError:
        """The :class:`~nodtamp.errors.LayoutError` for a scene no layout of which passed, naming the
        ``most`` objects whose placement failed most often."""
        ranked = list(self.by_object().items())[:most]
        kinds = {k: int(self.kinds[k]) for k in CHECK_KINDS}
        return LayoutError(scene, seed, self.tries, kinds, ranked, hint)


class TrackedPlacements(Mapping[str, Any]):
    """A read-only view of ``{object name: T_world_obj (4, 4)}`` that tells ``tally`` which poses a
    feasibility test reads."""

    def __init__(self, poses: Mapping[str, Any], tally: LayoutTally):
        self._poses, self._tally = poses, tally

    def __getitem__(self, name: str) -> Any:
        pose = self._poses[name]
        self._tally.read(name)
        return pose

    def __iter__(self) -> Iterator[str]:
        return iter(self._poses)

    def __len__(self) -> int:
        return len(self._poses)


class tallying:  # noqa: N801 -- used as a context manager, like contextlib's
    """``with tallying() as tally:`` makes ``tally`` the current one (check primitives report to it)."""

    def __enter__(self) -> LayoutTally:
        self._tally = LayoutTally()
        self._token = _CURRENT.set(self._tally)
        return self._tally

    def __exit__(self, *exc: object) -> None:
        _CURRENT.reset(self._token)


def note_check(kind: str, ok: bool) -> bool:
    """Report one run of a check primitive (``kind`` ``reach`` or ``approach``) to the current tally, if
    any, under the name of the function that called the primitive; returns ``ok``."""
    tally = _CURRENT.get()
    if tally is not None:
        tally.check(kind, sys._getframe(2).f_code.co_name, ok)
    return ok
