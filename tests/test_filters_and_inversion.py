"""Command filter against its closed form; thrust-vector inversion round trip."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.attitude import invert_thrust_vector, thrust_vector
from controllers.filters import CommandFilter


@pytest.mark.parametrize("dt", [0.001, 0.01, 0.05])
def test_critically_damped_step_matches_closed_form(dt):
    """Exact discretization: samples equal x(t) = 1 − (1 + ωt)·e^(−ωt) for any period.

    The acceleration is the mean over the coming period, (v(t + dt) − v(t))/dt.
    """
    omega = 40.0
    f = CommandFilter(omega, 1.0, dt)
    f.update(0.0)  # initialize at rest on 0
    f.reset()
    f.update(0.0)
    for k in range(1, 40):
        x, v, a = f.update(1.0)
        t = (k - 1) * dt
        assert x == pytest.approx(1 - (1 + omega * t) * math.exp(-omega * t), abs=1e-12)
        assert v == pytest.approx(omega**2 * t * math.exp(-omega * t), abs=1e-9)
        v_next = omega**2 * (t + dt) * math.exp(-omega * (t + dt))
        assert a == pytest.approx((v_next - v) / dt, rel=1e-9, abs=1e-9)


def test_filter_starts_at_rest_on_the_first_command():
    f = CommandFilter(50.0, 1.0, 0.001)
    assert f.update(0.7) == (0.7, 0.0, 0.0)
    assert f.update(0.7) == pytest.approx((0.7, 0.0, 0.0))


def test_filter_tracks_a_slow_sine_with_consistent_derivatives():
    """Steady state on sin(t): x is the continuous filter's output delayed by the hold's dt/2,
    and v and a are the derivatives of that same signal."""
    dt, omega, zeta = 0.001, 60.0, 0.95
    f = CommandFilter(omega, zeta, dt)
    out = np.array([f.update(math.sin(k * dt)) for k in range(6000)])
    x, v, a = out[3000:].T
    t = np.arange(3000, 6000) * dt
    gain = omega**2 / complex(omega**2 - 1, 2 * zeta * omega)  # H(j·1)
    signal = abs(gain) * np.sin(t + np.angle(gain) - dt / 2)
    np.testing.assert_allclose(x, signal, atol=1e-7)
    np.testing.assert_allclose(v[1:-1], (x[2:] - x[:-2]) / (2 * dt), atol=5e-4)
    np.testing.assert_allclose(a[1:-1], (v[2:] - v[1:-1]) / dt, atol=1e-9)
    np.testing.assert_allclose(a, -abs(gain) * np.sin(t + np.angle(gain)), atol=5e-3)


def test_inversion_round_trips(rng):
    for _ in range(500):
        magnitude = rng.uniform(1, 30)
        roll, pitch, yaw = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        ux, uy, uz = thrust_vector(magnitude, roll, pitch, yaw)
        np.testing.assert_allclose(invert_thrust_vector(ux, uy, uz, yaw), (magnitude, roll, pitch), atol=1e-10)


def test_inversion_of_the_corrected_u1y():
    """Erratum: u1y = u1(cosφ sinθ sinψ − sinφ cosψ), the third column of Rz(ψ)Ry(θ)Rx(φ)."""
    roll, pitch, yaw = 0.2, -0.3, 1.1
    _, uy, _ = thrust_vector(1.0, roll, pitch, yaw)
    expected_uy = math.cos(roll) * math.sin(pitch) * math.sin(yaw) - math.sin(roll) * math.cos(yaw)
    assert uy == pytest.approx(expected_uy)
    assert invert_thrust_vector(0.0, 0.0, 0.0, yaw) == (0.0, 0.0, 0.0)
