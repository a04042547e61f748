"""Rotations and quaternions: known values, and property tests of the round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from topo_nav.core.rotations import (
    quaternion_xyzw_from_rpy,
    rotation_2d,
    rotation_from_quaternion_xyzw,
    rotation_from_rpy,
    yaw_from_quaternion_xyzw,
)

angle = st.floats(-math.pi, math.pi, allow_nan=False)
#: Pitch away from +-90 degrees, where yaw and roll are one degree of freedom.
pitch = st.floats(-1.5, 1.5, allow_nan=False)
quaternion = st.lists(st.floats(-10, 10, allow_nan=False), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 1e-3
)


def test_known_values():
    np.testing.assert_allclose(rotation_2d(np.pi / 2) @ [1.0, 0.0], [0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(rotation_from_quaternion_xyzw([0, 0, 0, 1]), np.eye(3))
    s = math.sqrt(0.5)
    rz = rotation_from_quaternion_xyzw([0, 0, s, s])  # 90 degrees about z
    np.testing.assert_allclose(rz, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    rx = rotation_from_quaternion_xyzw([1, 0, 0, 0])  # 180 degrees about x
    np.testing.assert_allclose(rx, np.diag([1, -1, -1]), atol=1e-12)
    np.testing.assert_allclose(quaternion_xyzw_from_rpy(0, 0, np.pi / 2), [0, 0, s, s])
    assert yaw_from_quaternion_xyzw([0, 0, s, s]) == pytest.approx(np.pi / 2)


@given(angle, pitch, angle)
def test_rpy_is_a_proper_rotation_whose_yaw_part_is_rotation_2d(r, p, y):
    m = rotation_from_rpy(r, p, y)
    np.testing.assert_allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(m) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation_from_rpy(0, 0, y)[:2, :2], rotation_2d(y), atol=1e-15)


@given(angle, pitch, angle)
def test_rpy_quaternion_matrix_round_trip(r, p, y):
    q = quaternion_xyzw_from_rpy(r, p, y)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    np.testing.assert_allclose(
        rotation_from_quaternion_xyzw(q), rotation_from_rpy(r, p, y), atol=1e-12
    )
    # yaw comes back (modulo 2 pi) whatever the pitch and roll
    back = yaw_from_quaternion_xyzw(q)
    assert abs(math.remainder(back - y, 2 * math.pi)) < 1e-9


@given(quaternion, st.floats(0.01, 100.0))
def test_quaternion_scale_and_sign_do_not_matter(q, k):
    r = rotation_from_quaternion_xyzw(q)
    np.testing.assert_allclose(rotation_from_quaternion_xyzw(-k * np.asarray(q)), r, atol=1e-12)
    assume(math.hypot(r[0, 0], r[1, 0]) > 1e-6)  # at pitch +-90 degrees yaw is undefined
    yaw = yaw_from_quaternion_xyzw(q)
    assert (
        abs(math.remainder(yaw - yaw_from_quaternion_xyzw(k * np.asarray(q)), 2 * math.pi)) < 1e-6
    )
    # the yaw is the matrix's Z-Y-X yaw
    assert abs(math.remainder(yaw - math.atan2(r[1, 0], r[0, 0]), 2 * math.pi)) < 1e-6


@settings(max_examples=20)
@given(st.lists(quaternion, min_size=1, max_size=8))
def test_batches_match_one_at_a_time(qs):
    q = np.array(qs)
    batch = rotation_from_quaternion_xyzw(q)
    assert batch.shape == (len(qs), 3, 3)
    for k, one in enumerate(qs):
        np.testing.assert_allclose(batch[k], rotation_from_quaternion_xyzw(one), atol=1e-15)
    np.testing.assert_allclose(
        yaw_from_quaternion_xyzw(q), [yaw_from_quaternion_xyzw(one) for one in qs], atol=1e-15
    )
    # a rotation turns the quaternion's own axis into itself
    axis = q[:, :3] / np.maximum(np.linalg.norm(q[:, :3], axis=1, keepdims=True), 1e-300)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", batch, axis), axis, atol=1e-9)


@pytest.mark.parametrize(
    ("q", "message"),
    [
        ([1, 0, 0], r"shape \(\.\.\., 4\)"),
        ([0, 0, 0, 0], "non-zero"),
        ([np.nan, 0, 0, 1], "finite"),
    ],
)
def test_bad_quaternions_are_named(q, message):
    with pytest.raises(ValueError, match=message):
        rotation_from_quaternion_xyzw(q)
    with pytest.raises(ValueError, match=message):
        yaw_from_quaternion_xyzw(q)
