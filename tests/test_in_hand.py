"""Where a picked object sits in the hand: the carried cloud registered onto the one seen in the hand."""

from __future__ import annotations

import numpy as np
import pytest

from nodtamp.errors import InvalidInputError
from nodtamp.geometry import axis_angle_to_matrix
from nodtamp.perception.in_hand import CHAMFER_CAP_M, MIN_GAIN, register_in_hand
from nodtamp.perception.registration import chamfer_distance


def bar_surface(rng: np.random.Generator, n: int, hide_face: int | None = None) -> np.ndarray:
    """(n, 3) points on the surface of an L of two bars (a frame's post and foot, metres, object frame),
    drawn uniformly per face; ``hide_face``: one face of the post left out (a finger hides it)."""
    boxes = [((-0.01, -0.01, 0.0), (0.01, 0.01, 0.20)), ((-0.01, -0.01, 0.0), (0.12, 0.01, 0.02))]
    pts = []
    for b, (lo, hi) in enumerate(boxes):
        lo, hi = np.array(lo), np.array(hi)
        for axis in range(3):
            for side in (0, 1):
                if b == 0 and hide_face == 2 * axis + side:
                    continue
                p = lo + rng.random((n // 12, 3)) * (hi - lo)
                p[:, axis] = (lo if side == 0 else hi)[axis]
                pts.append(p)
    return np.concatenate(pts)


def pose(R: np.ndarray, t: tuple[float, float, float]) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.fixture
def scene():
    """The object before the pick (world), the planned grasp and the hand after the lift."""
    rng = np.random.default_rng(3)
    T_world_obj = pose(axis_angle_to_matrix(np.array([0.0, 0.0, 0.7])), (0.5, 0.1, 0.0))
    before = bar_surface(rng, 2400) @ T_world_obj[:3, :3].T + T_world_obj[:3, 3]
    T_world_ee_grasp = pose(axis_angle_to_matrix(np.array([np.pi, 0.0, 0.0])), (0.5, 0.1, 0.12))
    T_world_ee_now = T_world_ee_grasp.copy()
    T_world_ee_now[:3, 3] += (0.05, -0.02, 0.15)
    return rng, T_world_obj, before, T_world_ee_grasp, T_world_ee_now


def seen_now(rng, T_world_obj, T_world_ee_grasp, T_world_ee_now, T_slip):
    """A fresh draw of the object's cloud, carried by the hand and moved in it by ``T_slip`` (world, about the
    carried object), one face hidden."""
    T_carry = T_world_ee_now @ np.linalg.inv(T_world_ee_grasp)
    T = T_slip @ T_carry @ T_world_obj
    return bar_surface(rng, 2400, hide_face=1) @ T[:3, :3].T + T[:3, 3]


def test_a_few_millimetres_in_the_hand_are_found_and_corrected(scene):
    rng, T_world_obj, before, G, now = scene
    carried = before @ (now @ np.linalg.inv(G))[:3, :3].T + (now @ np.linalg.inv(G))[:3, 3]
    centre = carried.mean(axis=0)
    R = axis_angle_to_matrix(np.array([0.0, 0.0, np.radians(1.0)]))
    T_slip = pose(R, tuple(centre - R @ centre + np.array([0.0, 0.004, 0.0])))  # 4 mm and 1 deg about it
    cloud_now = seen_now(rng, T_world_obj, G, now, T_slip)
    fit, corrected = register_in_hand(before, G, now, cloud_now)
    truth = carried @ T_slip[:3, :3].T + T_slip[:3, 3]
    true_shift = np.linalg.norm(truth - carried, axis=1)
    assert fit.believed and fit.chamfer_after_m <= (1 - MIN_GAIN) * fit.chamfer_before_m
    assert abs(fit.shift_max_m - true_shift.max()) < 0.001 and fit.shift_max_m > 0.003
    assert np.linalg.norm(corrected - truth, axis=1).max() < 0.001
    assert set(fit.to_dict()) == {"shift_median_m", "shift_max_m", "chamfer_before_m", "chamfer_after_m",
                                  "believed", "n_pairs"}


def test_an_object_where_the_plan_holds_it_moves_less_than_a_millimetre(scene):
    rng, T_world_obj, before, G, now = scene
    cloud_now = seen_now(rng, T_world_obj, G, now, np.eye(4))
    fit, corrected = register_in_hand(before, G, now, cloud_now)
    carried = before @ (now @ np.linalg.inv(G))[:3, :3].T + (now @ np.linalg.inv(G))[:3, 3]
    assert fit.shift_max_m < 0.001
    assert np.linalg.norm(corrected - carried, axis=1).max() < 0.001
    assert chamfer_distance(carried, cloud_now, CHAMFER_CAP_M) == pytest.approx(fit.chamfer_before_m)


def test_bad_input_names_what_is_wrong(scene):
    _, _, before, G, now = scene
    with pytest.raises(InvalidInputError, match="cloud in the hand"):
        register_in_hand(before, G, now, np.full((10, 3), np.nan))
    with pytest.raises(InvalidInputError, match="T_world_ee_grasp"):
        register_in_hand(before, np.eye(3), now, before)
