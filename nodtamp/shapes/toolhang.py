"""ToolHang sets (after robomimic's ToolHang task): consistent (stand, frame, tool) triples, their fixed
train / test splits and the three part families.

The parts are a stand with a hole (:mod:`nodtamp.shapes.stand`), an L-shaped frame whose peg goes into the
hole and whose hook arm carries the tool (:mod:`nodtamp.shapes.hang_frame`), and a tool (ring + flat handle
bar) hung on the hook (:mod:`nodtamp.shapes.tool`).

Parts of one set are mutually consistent: ``stand.hole_radius = frame.peg_radius + 0.005`` and
``tool.ring_inner_radius >= frame.arm_radius + 0.008``. Use ``toolhang_set`` to get such a triple.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from nodtamp.errors import InvalidInputError, UnknownNameError
from nodtamp.shapes.base import ShapeInstance
from nodtamp.shapes.family import Family, relative_difference
from nodtamp.shapes.hang_frame import HangFrame
from nodtamp.shapes.stand import Stand
from nodtamp.shapes.tool import Tool

HOLE_CLEARANCE = 0.005  # stand hole radius - frame peg radius
RING_CLEARANCE = 0.008  # minimum tool ring inner radius - frame arm radius

ToolHangSet = tuple[Stand, HangFrame, Tool]
SPLITS = ("train", "test")
N_TRAIN, N_TEST = 24, 9
TRAIN_SEED, TEST_SEED = 1005, 2005


def sample_toolhang(rng: np.random.Generator, names: tuple[str, str, str] | None = None) -> ToolHangSet:
    """A random consistent (stand, frame, tool) triple; ``names`` = (stand, frame, tool) names or defaults.

    Ranges (metres): peg radius 6-8 mm, peg length 0.18-0.24, arm radius 5-6 mm, arm length 0.08-0.12, tip
    0.015-0.025; plate 0.12-0.16 wide, post 0.038-0.045 wide and 0.08-0.1 tall; ring hole = arm radius +
    8-12 mm, ring bar 5-6 mm, handle 0.10-0.14 x 0.018-0.022 x 7 mm-(2 ring bar - 1 mm).
    """
    stand_name, frame_name, tool_name = names or ("", "", "")
    frame = HangFrame(
        peg_radius=rng.uniform(0.006, 0.008),
        peg_length=rng.uniform(0.18, 0.24),
        arm_radius=rng.uniform(0.005, 0.006),
        arm_length=rng.uniform(0.08, 0.12),
        tip_height=rng.uniform(0.015, 0.025),
        name=frame_name,
    )
    stand = Stand(
        plate_width=rng.uniform(0.12, 0.16),
        post_width=rng.uniform(0.038, 0.045),
        post_height=rng.uniform(0.08, 0.10),
        hole_radius=frame.peg_radius + HOLE_CLEARANCE,
        name=stand_name,
    )
    bar = rng.uniform(0.005, 0.006)
    tool = Tool(
        ring_inner_radius=frame.arm_radius + RING_CLEARANCE + rng.uniform(0.0, 0.004),
        ring_bar_radius=bar,
        handle_length=rng.uniform(0.10, 0.14),
        handle_width=rng.uniform(0.018, 0.022),
        handle_thickness=rng.uniform(0.007, 2 * bar - 0.001),
        name=tool_name,
    )
    return stand, frame, tool


def demo_toolhang() -> ToolHangSet:
    """The fixed, mid-sized demo triple (element 0 of the train split)."""
    frame = HangFrame(
        peg_radius=0.007,
        peg_length=0.21,
        arm_radius=0.0055,
        arm_length=0.10,
        tip_height=0.02,
        name="frame_demo",
    )
    stand = Stand(
        plate_width=0.14,
        post_width=0.04,
        post_height=0.09,
        hole_radius=frame.peg_radius + HOLE_CLEARANCE,
        name="stand_demo",
    )
    tool = Tool(
        ring_inner_radius=frame.arm_radius + 0.01,
        ring_bar_radius=0.0055,
        handle_length=0.12,
        handle_width=0.02,
        handle_thickness=0.008,
        name="tool_demo",
    )
    return stand, frame, tool


def _names(split: str, i: int) -> tuple[str, str, str]:
    return (f"stand_{split}_{i:02d}", f"frame_{split}_{i:02d}", f"tool_{split}_{i:02d}")


@functools.cache
def _toolhang_sets(split: str) -> tuple[ToolHangSet, ...]:
    if split == "train":
        rng = np.random.default_rng(TRAIN_SEED)
        return (demo_toolhang(), *(sample_toolhang(rng, _names("train", i)) for i in range(1, N_TRAIN)))
    train = _toolhang_sets("train")
    rng = np.random.default_rng(TEST_SEED)
    test: list[ToolHangSet] = []
    while len(test) < N_TEST:
        candidate = sample_toolhang(rng, _names("test", len(test)))
        # Held out: every part differs by >= 5 % in some parameter from the same part of every train set.
        if all(relative_difference(c, t[k]) >= 0.05 for t in train for k, c in enumerate(candidate)):
            test.append(candidate)
    return tuple(test)


def toolhang_set(source: int | np.random.Generator = 0, split: str = "train") -> ToolHangSet:
    """A consistent (stand, frame, tool) triple.

    ``source`` a numpy Generator: a freshly sampled triple. ``source`` an int: the fixed triple of that
    index in ``split`` ("train": 24 triples, index 0 = demo; "test": 9 held-out triples). The
    Stand/Frame/Tool families' ``train_instances()[i]`` / ``test_instances()[i]`` are the parts of triple i.
    """
    if isinstance(source, np.random.Generator):
        return sample_toolhang(source)
    if split not in SPLITS:
        raise UnknownNameError("split", split, SPLITS)
    if isinstance(source, bool) or not isinstance(source, (int, np.integer)):
        raise InvalidInputError("source", type(source).__name__, "an int index or a numpy.random.Generator")
    sets = _toolhang_sets(split)
    if not 0 <= source < len(sets):
        raise InvalidInputError("source", source, f"an index in [0, {len(sets) - 1}] for split {split!r}")
    return sets[int(source)]


class _ToolHangPartFamily(Family):
    """Family of one ToolHang part; instance i of a split is part ``part`` of ``toolhang_set(i, split)``."""

    part: int = 0

    def sample(self, rng: np.random.Generator, name: str | None = None) -> ShapeInstance:
        instance = sample_toolhang(rng)[self.part]
        return dataclasses.replace(instance, name=name) if name else instance

    def demo_instance(self) -> ShapeInstance:
        return demo_toolhang()[self.part]

    def _build_train(self) -> list[ShapeInstance]:
        return [s[self.part] for s in _toolhang_sets("train")]

    def _build_test(self) -> list[ShapeInstance]:
        return [s[self.part] for s in _toolhang_sets("test")]


class StandFamily(_ToolHangPartFamily):
    """Stands of the ToolHang sets (see ``toolhang_set``)."""

    category = "stand"
    part = 0


class FrameFamily(_ToolHangPartFamily):
    """L-shaped hook frames of the ToolHang sets (see ``toolhang_set``)."""

    category = "frame"
    part = 1


class ToolFamily(_ToolHangPartFamily):
    """Ring tools of the ToolHang sets (see ``toolhang_set``)."""

    category = "tool"
    part = 2
