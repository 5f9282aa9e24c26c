"""The paper's exponentially convergent disturbance observer on the attitude channels (1 or N vehicles)."""

from __future__ import annotations

import numpy as np


class DisturbanceObserver:
    """Estimate d in ``Θ̈ = u − a·Θ̇ + d`` on the three attitude channels from the rates Θ̇ and inputs u.

    The corrected form of the paper's observer (its summary prints Θ for Θ̇):
    ``d̂ = μ + n·Θ̇`` and ``μ̇ = n(a·Θ̇ − u) − n·d̂``, so that ``d̃̇ + n·d̃ = ḋ``: the
    error of a constant disturbance decays like e^(−n·t). μ is integrated with
    forward Euler at the control period (stable for n·dt < 2). The channels are
    independent; one object serves all three because a call per channel would cost
    more than the arithmetic on the per-step path.

    Args:
      gain: observer gain n per channel (roll, pitch, yaw), 1/s.
      damping_rate: the model's a = l·K/I per channel, 1/s.
      dt: sample period, s.

    Attributes:
      mu: the observer's internal state μ per channel, rad/s².
    """

    __slots__ = ("_a", "_n", "dt", "mu")

    def __init__(self, gain: tuple[float, float, float], damping_rate: tuple[float, float, float], dt: float):
        self._n, self._a, self.dt = tuple(gain), tuple(damping_rate), dt
        self.mu = (0.0, 0.0, 0.0)

    def reset(self) -> None:
        """Restart from μ = 0; the first estimate is then n·Θ̇ (zero for a vehicle at rest)."""
        self.mu = (0.0, 0.0, 0.0)

    def estimate(self, roll_rate: float, pitch_rate: float, yaw_rate: float) -> tuple[float, float, float]:
        """The current estimates d̂ = μ + n·Θ̇, rad/s², for the measured rates Θ̇ (rad/s)."""
        (m1, m2, m3), (n1, n2, n3) = self.mu, self._n
        return m1 + n1 * roll_rate, m2 + n2 * pitch_rate, m3 + n3 * yaw_rate

    def compensate(self, r1: float, r2: float, r3: float, u1: float, u2: float, u3: float) -> tuple[float, ...]:
        """Subtract the estimates from the inputs and advance μ over the period they are held.

        Args:
          r1, r2, r3: measured rates Θ̇ (roll, pitch, yaw) at the start of the period, rad/s.
          u1, u2, u3: the inputs before compensation, rad/s².

        Returns:
          (compensated inputs u − d̂ of the three channels in rad/s², then the estimates d̂ in rad/s²).
        """
        (m1, m2, m3), (n1, n2, n3), (a1, a2, a3), dt = self.mu, self._n, self._a, self.dt
        d1, d2, d3 = m1 + n1 * r1, m2 + n2 * r2, m3 + n3 * r3
        u1, u2, u3 = u1 - d1, u2 - d2, u3 - d3
        self.mu = (m1 + dt * n1 * (a1 * r1 - u1 - d1), m2 + dt * n2 * (a2 * r2 - u2 - d2),
                   m3 + dt * n3 * (a3 * r3 - u3 - d3))  # fmt: skip
        return u1, u2, u3, d1, d2, d3


class BatchDisturbanceObservers:
    """:class:`DisturbanceObserver` on the three attitude channels of N vehicles (arrays of shape (3, N))."""

    def __init__(self, gain: np.ndarray, damping_rate: np.ndarray, enabled: np.ndarray, dt: float):
        self.gain, self.damping_rate, self.enabled, self.dt = gain, damping_rate, enabled, dt
        self.any, self.all = bool(enabled.any()), bool(enabled.all())
        self.mu = np.zeros_like(gain)
        self._no_estimate = np.full_like(gain, np.nan)  # what a disabled observer returns, every tick
        self._no_estimate.flags.writeable = False
        self._dt_gain = dt * gain  # the scalar law's dt·n, which it computes first

    def reset(self) -> None:
        self.mu = np.zeros_like(self.gain)

    def compensate_all(self, rate: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The three channels at once: ``rate`` and ``control`` have shape (3, N)."""
        if not self.any:
            return control, self._no_estimate
        n = self.gain
        d_hat = self.mu + n * rate
        u = control - d_hat
        self.mu = self.mu + self._dt_gain * (self.damping_rate * rate - u - d_hat)
        if self.all:
            return u, d_hat
        self.mu = np.where(self.enabled, self.mu, 0.0)
        return np.where(self.enabled, u, control), np.where(self.enabled, d_hat, np.nan)
