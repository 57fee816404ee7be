"""Which grasp variant a pick takes: the first the arm can carry out, in the look-ahead's order, which is asked
only where it can matter."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.planning.grasp_variants import HALF_TURN_Z, first_carried_out


@pytest.mark.parametrize("ok", [(True, True), (True, False), (False, True), (False, False)])
@pytest.mark.parametrize("look", [[0, 1], [1, 0]])
def test_first_carried_out_answers_as_if_ordered_first(ok, look):
    reached: list[int] = []
    asked: list[int] = []

    def reach(k: int) -> bool:
        reached.append(k)
        return ok[k]

    def order() -> list[int]:
        asked.append(1)
        return look

    k, r = first_carried_out(2, reach, bool, order)
    eager = next((j for j in look if ok[j]), look[-1])  # the look-ahead first, then the first that works
    if ok[0]:
        assert k == eager and r == ok[k]
    else:  # no look-ahead; the same answer where one works, else the failure of the last one tried
        assert k == 1 and r == ok[1] and (k == eager or not ok[1])
    assert len(reached) == len(set(reached))  # each variant's motion planned at most once
    assert asked == ([1] if ok[0] else [])


def test_without_an_order_the_variants_go_in_turn():
    reached: list[int] = []
    k, r = first_carried_out(2, lambda k: (reached.append(k), k == 0)[1], bool, None)
    assert (k, r, reached) == (0, True, [0])
    k, r = first_carried_out(1, lambda k: False, bool, lambda: pytest.fail("one variant needs no order"))
    assert (k, r) == (0, False)


def test_half_turn_keeps_the_approach_axis():
    assert np.allclose(HALF_TURN_Z[:3, 2], [0, 0, 1]) and np.allclose(HALF_TURN_Z @ HALF_TURN_Z, np.eye(4))
