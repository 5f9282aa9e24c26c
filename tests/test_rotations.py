"""Rotations: round trips, known angles, Euler-rate maps against finite differences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadsim import rotations as rot


def _random_angles(rng, n=200):
    return np.column_stack([rng.uniform(-1.4, 1.4, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-3.1, 3.1, n)])


def test_euler_quaternion_round_trip(rng):
    for roll, pitch, yaw in _random_angles(rng):
        q = rot.euler_to_quat(roll, pitch, yaw)
        assert math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-14)
        np.testing.assert_allclose(rot.quat_to_euler(*q), (roll, pitch, yaw), atol=1e-12)


def test_known_quaternions():
    s = math.sqrt(0.5)
    np.testing.assert_allclose(rot.euler_to_quat(0, 0, math.pi / 2), (s, 0, 0, s), atol=1e-15)
    np.testing.assert_allclose(rot.euler_to_quat(math.pi / 2, 0, 0), (s, s, 0, 0), atol=1e-15)
    np.testing.assert_allclose(rot.euler_to_quat(0, math.pi / 2, 0), (s, 0, s, 0), atol=1e-15)


def test_matrix_is_zyx_composition(rng):
    def rx(a):
        return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])

    def ry(a):
        return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])

    def rz(a):
        return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])

    for roll, pitch, yaw in _random_angles(rng, 50):
        expected = rz(yaw) @ ry(pitch) @ rx(roll)
        np.testing.assert_allclose(rot.quat_to_matrix_array(rot.euler_to_quat(roll, pitch, yaw)), expected, atol=1e-12)


def test_euler_rates_match_finite_differences(rng):
    """Integrate a body rate for a tiny step; the Euler angles must move at the mapped rates."""
    h = 1e-6
    for roll, pitch, yaw in _random_angles(rng, 50):
        omega = rng.normal(size=3)
        rates = rot.body_rates_to_euler_rates(roll, pitch, *omega)
        r = rot.quat_to_matrix_array(rot.euler_to_quat(roll, pitch, yaw))
        wx, wy, wz = omega * h
        skew = np.array([[0, -wz, wy], [wz, 0, -wx], [-wy, wx, 0]])
        moved = r @ (np.eye(3) + skew + skew @ skew / 2)  # R·exp([ω]h) to second order
        u, _, vt = np.linalg.svd(moved)
        moved = u @ vt
        angles = np.array(
            [
                math.atan2(moved[2, 1], moved[2, 2]),
                math.asin(-moved[2, 0]),
                math.atan2(moved[1, 0], moved[0, 0]),
            ]
        )
        delta = (angles - np.array([roll, pitch, yaw]) + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(delta / h, rates, rtol=1e-4, atol=1e-4)


def test_rate_maps_are_inverse(rng):
    for roll, pitch, _ in _random_angles(rng, 50):
        omega = rng.normal(size=3)
        rates = rot.body_rates_to_euler_rates(roll, pitch, *omega)
        np.testing.assert_allclose(rot.euler_rates_to_body_rates(roll, pitch, *rates), omega, atol=1e-12)


@pytest.mark.parametrize(("angle", "previous", "expected"), [
    (3.1, -3.1, 3.1 - 2 * math.pi),
    (-3.1, 3.1, -3.1 + 2 * math.pi),
    (0.2, 12.6, 0.2 + 4 * math.pi),
    (1.0, 1.1, 1.0),
])  # fmt: skip
def test_unwrap_angle(angle, previous, expected):
    assert rot.unwrap_angle(angle, previous) == pytest.approx(expected)


def test_vectorized_forms_agree_with_scalar(rng):
    angles = _random_angles(rng, 100)
    angles[:, 2] = np.linspace(0, 1, 100)  # a continuous yaw so unwrapping is the identity
    quats = np.array([rot.euler_to_quat(*a) for a in angles])
    np.testing.assert_allclose(rot.quat_to_euler_array(quats), angles, atol=1e-12)
    tilt = rot.tilt_angle_array(quats)
    expected = np.arccos(np.cos(angles[:, 0]) * np.cos(angles[:, 1]))
    np.testing.assert_allclose(tilt, expected, atol=1e-7)
    np.testing.assert_array_equal(rot.wxyz_to_xyzw(np.array([1.0, 2.0, 3.0, 4.0])), [2.0, 3.0, 4.0, 1.0])


def test_array_forms_of_euler_to_quat_and_euler_rates_agree_with_scalar(rng):
    angles = _random_angles(rng, 50)
    rates = rng.uniform(-3, 3, (50, 3))
    np.testing.assert_allclose(np.array(rot.euler_to_quat_array(*angles.T)).T,
                               [rot.euler_to_quat(*a) for a in angles], rtol=0, atol=1e-15)  # fmt: skip
    got = np.array(rot.body_rates_to_euler_rates_array(angles[:, 0], angles[:, 1], *rates.T)).T
    want = [rot.body_rates_to_euler_rates(a[0], a[1], *w) for a, w in zip(angles, rates)]
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-14)
