"""Demo segmentation: split a recorded demonstration into skills at its kinematic switches.

A skill ends at a kinematic switch (paper, appendix "Demonstration extraction"): a gripper close (a
pick: the fingers are about to touch the object) or a gripper open (a place / insert / hang: the held
object is let go where it has to be). Between a close and the next open the fingers hold one object
(read from the recorded finger contacts); the target of the object-object skill is the object that the
held object touches (recorded object contacts) during the hold or just after it is let go, or when it
touches none, the object nearest to it at release. Each segment is trimmed to the last ``horizon``
control rows before its switch (the paper keeps 20-50), so transit/transfer motion planning does the
free motion and the skill keeps its contact-rich part; a demonstrator's skill label may ask for more
(its ``horizon``: rows, or null for the whole stretch) where the part that needs the demo is longer.

Only what a teleoperated robot logs is read: TCP poses, gripper commands, contacts and the initial
object clouds. ``T_world_obj``, ``held_object`` and the ``scene`` record are ground truth and unused.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nodtamp.errors import DemoFormatError, InvalidInputError, NodTampError
from nodtamp.geometry import invert_pose, transform_points
from nodtamp.skills.demo import Demo, load_demo
from nodtamp.skills.modes import HAND_OBJECT, OBJECT_OBJECT

__all__ = [
    "DEFAULT_HORIZON",
    "Segment",
    "read_demo",
    "segment_demo",
    "skill_type",
    "validate_demo",
]

DEFAULT_HORIZON = 20
PICK = "pick"
# The skill type of an object-object segment when the demo carries no label naming one: what one does
# with a held object to a target of that category.
TARGET_VERBS = {"cabinet": "insert", "stand": "insert", "frame": "hang", "bin": "place", "bowl": "place"}
# Rows after the release in which the let-go object may still come to rest on its target (the bin demo
# lets the mug go 1 cm above the floor).
RELEASE_SETTLE_ROWS = 20


@dataclass(frozen=True)
class Segment:
    """One skill segment of a demo.

    Fields:
        name: skill type (``pick`` for hand-object segments; for object-object ones the verb the demo's
            label gives, e.g. ``insert``, ``hang`` or a new one such as ``stack``; see :func:`skill_type`).
        label: demo-specific skill name (the demonstrator's label when the demo carries one, e.g.
            ``mug_handle_pick``; otherwise ``<demo>_<index>_<name>``).
        mode: ``hand-object`` or ``object-object``.
        objects: ``(object,)`` for hand-object, ``(in_hand, target)`` for object-object.
        start, end: trimmed row range ``[start, end)``; ``end`` is the switch row (first row with the new
            gripper command), so row ``end - 1`` is the last pose before it.
        switch: the switch row (== end); grasp_row: for object-object, the row the held object was grasped
            (its pick's switch); contact_row: first row of the new contact (finger contact for a pick,
            held-target contact for object-object), -1 when none was recorded.
        demo: demo name; path: the file it came from ("" for in-memory demos).
    """

    name: str
    label: str
    mode: str
    objects: tuple[str, ...]
    start: int
    end: int
    switch: int
    grasp_row: int
    contact_row: int
    demo: str
    path: str = ""

    def __len__(self) -> int:
        return self.end - self.start


# ----------------------------------------------------------------------------------------------- reading


def read_demo(path: str | os.PathLike[str]) -> Demo:
    """:func:`nodtamp.demos.load_demo` plus the checks segmentation relies on; every problem with the
    files is a ``DemoFormatError`` naming the file and the problem."""
    p = Path(path)
    try:
        demo = load_demo(p)
    except NodTampError:
        raise
    except KeyError as e:
        raise DemoFormatError(str(p.with_suffix(".json")), f"missing field {e.args[0]!r}") from e
    except (OSError, ValueError, TypeError, zipfile.BadZipFile) as e:
        raise DemoFormatError(str(p), f"unreadable demo ({type(e).__name__}: {e})") from e
    validate_demo(demo, str(p.with_suffix(".npz")))
    return demo


def validate_demo(demo: Demo, path: str = "<in-memory demo>") -> None:
    """Shapes, dtypes and the presence of an initial cloud for every object; raises ``DemoFormatError``."""
    s = demo.steps
    T, K = len(s), len(s.object_names)
    expected = {
        "T_world_ee": (T, 4, 4),
        "gripper_closed": (T,),
        "finger_contacts": (T, K, 2),
        "object_contacts": (T, K, K),
        "table_contacts": (T, K),
    }
    for key, shape in expected.items():
        got = np.shape(getattr(s, key))
        if got != shape:
            raise DemoFormatError(
                path, f"array {key!r} has shape {got}, expected {shape} (T={T} rows, K={K})"
            )
    if T < 2:
        raise DemoFormatError(path, f"{T} rows; a demo needs at least 2")
    if not np.all(np.isfinite(s.T_world_ee)):
        raise DemoFormatError(path, "T_world_ee has NaN or inf entries")
    if len(set(s.object_names)) != K or K == 0:
        raise DemoFormatError(path, f"object_names {list(s.object_names)} must be non-empty and unique")
    missing = [n for n in s.object_names if n not in demo.clouds]
    if missing:
        raise DemoFormatError(path, f"no initial point cloud 'cloud/<object>' for objects {missing}")
    for n in s.object_names:
        if len(demo.clouds[n].points) < 8:
            raise DemoFormatError(path, f"cloud/{n} has {len(demo.clouds[n].points)} points, expected >= 8")


# ----------------------------------------------------------------------------------------------- segmenting


def _first(rows: np.ndarray) -> int:
    return int(rows[0]) if len(rows) else -1


def skill_type(label: dict | None, target_category: str) -> str:
    """The skill type of an object-object segment from its demonstrator label ``{"name": ..., "type": ...}``.

    An explicit ``type`` wins; otherwise the label name's last word (``mug_bin_place`` -> ``place``,
    ``bowl_stack`` -> ``stack``, ``tool_hang`` -> ``hang``). Any word may be a skill type: the domain's
    ``symbolic.json`` says which relation it adds, and emission names the line to add for a type it does
    not know. Without a label, the target's category decides (``TARGET_VERBS``, else ``place``).
    """
    if label:
        explicit = label.get("type")
        if explicit:
            return str(explicit).lower()
        words = [w for w in str(label.get("name") or "").lower().split("_") if w.isalpha()]
        if words and words[-1] != PICK:
            return words[-1]
    return TARGET_VERBS.get(target_category, "place")


def segment_demo(
    demo: Demo, horizon: int | None = DEFAULT_HORIZON, path: str | None = None
) -> tuple[Segment, ...]:
    """The demo's skill segments in order (see the module docstring).

    ``horizon``: rows kept before each switch (``None``: the whole stretch since the previous switch).
    Raises ``DemoFormatError`` when the demo has no gripper switch, or a close where the fingers touch
    no object. Demonstrator labels (``demo.skills``) name the segments (matched by order) and may ask for
    a longer horizon.
    """
    where = path or demo.meta.get("path") or f"<demo {demo.name}>"
    if horizon is not None and (int(horizon) != horizon or horizon < 1):
        raise InvalidInputError("horizon", horizon, "an integer >= 1 (rows kept before a switch) or None")
    validate_demo(demo, where)
    s = demo.steps
    names = s.object_names
    cats = {n: demo.clouds[n].category for n in names}
    closed = np.asarray(s.gripper_closed, dtype=bool)
    switches = np.flatnonzero(closed[1:] != closed[:-1]) + 1
    if len(switches) == 0:
        raise DemoFormatError(where, "gripper_closed never switches: no kinematic switch to segment at")
    labels = [sk.get("name") for sk in demo.skills] if demo.skills else []
    for n, sk in enumerate(demo.skills or ()):
        t = sk.get("type")
        if t is not None and not (isinstance(t, str) and t.replace("_", "").isalnum() and t[0].isalpha()):
            raise DemoFormatError(where, f"skills[{n}].type is {t!r}: expected a word such as 'place' or 'stack'")
    both = np.asarray(s.finger_contacts, dtype=bool).all(-1)  # (T, K): both fingers on object k
    contacts = np.asarray(s.object_contacts, dtype=bool)
    T = len(s)

    segments: list[Segment] = []
    prev_end = 0
    for i, row in enumerate(switches):
        row = int(row)
        nxt = int(switches[i + 1]) if i + 1 < len(switches) else T
        if closed[row]:  # a close: pick of the object both fingers then hold
            held_rows = both[row:nxt].sum(0)
            if held_rows.max() == 0:
                raise DemoFormatError(
                    where, f"gripper closes at row {row} but the fingers touch no object before row {nxt}"
                )
            k = int(np.argmax(held_rows))
            seg = dict(
                name=PICK,
                mode=HAND_OBJECT,
                objects=(names[k],),
                grasp_row=row,
                contact_row=row + _first(np.flatnonzero(both[row:nxt, k])),
            )
        else:  # an open: the object held since the last close is let go on its target
            if not segments or segments[-1].mode != HAND_OBJECT:
                prev_end = row
                continue  # an open with nothing held (e.g. the demo starts closed)
            pick = segments[-1]
            held = pick.objects[0]
            k = names.index(held)
            c0 = pick.switch
            window = slice(c0, min(T, row + RELEASE_SETTLE_ROWS + 1))
            already = contacts[c0, k]  # objects touching the held one before it was lifted
            counts = contacts[window, k].sum(0) * ~already
            counts[k] = 0
            if counts.max() > 0:
                j = int(np.argmax(counts))
                contact_row = c0 + _first(np.flatnonzero(contacts[window, k, j]))
            else:  # no contact recorded: the object nearest the held one where it was let go
                moved = transform_points(
                    s.T_world_ee[row - 1] @ invert_pose(s.T_world_ee[c0]),
                    np.asarray(demo.clouds[held].points, dtype=float),
                )
                d = [np.inf if n == held else _cloud_distance(moved, demo.clouds[n].points) for n in names]
                j, contact_row = int(np.argmin(d)), -1
            target = names[j]
            label = demo.skills[len(segments)] if len(segments) < len(labels) else None
            seg = dict(
                name=skill_type(label, cats[target]),
                mode=OBJECT_OBJECT,
                objects=(held, target),
                grasp_row=c0,
                contact_row=contact_row,
            )
        n = len(segments)
        keep = _skill_horizon(demo, n, horizon, where)
        start = prev_end if keep is None else max(prev_end, row - keep)
        if row - start < 1:
            raise DemoFormatError(where, f"switch at row {row} leaves an empty segment")
        label = labels[n] if n < len(labels) and labels[n] else f"{demo.name}_{n}_{seg['name']}"
        segments.append(
            Segment(label=label, start=start, end=row, switch=row, demo=demo.name, path=path or "", **seg)
        )
        prev_end = row
    return tuple(segments)


def _skill_horizon(demo: Demo, n: int, horizon: int | None, where: str) -> int | None:
    """Rows the ``n``-th segment keeps (None: all since the previous switch): ``horizon``, or more where
    the demonstrator's label for that skill asks for more (a threading motion whose free part is
    narrow, e.g. a ring over a hook's tip)."""
    if horizon is None:
        return None
    if n < len(demo.skills) and "horizon" in demo.skills[n]:
        h = demo.skills[n]["horizon"]
        if h is not None and (not isinstance(h, int) or isinstance(h, bool) or h < 1):
            raise DemoFormatError(
                where, f"skills[{n}].horizon is {h!r}: expected an integer >= 1 (rows kept) or null (all rows)"
            )
        return None if h is None else max(h, int(horizon))
    return int(horizon)


def _cloud_distance(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.asarray(b, dtype=float)).query(np.asarray(a, dtype=float))
    return float(d.min())
