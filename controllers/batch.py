"""The control laws vectorized over N vehicles with NumPy, for campaigns.

The same laws as :mod:`controllers.eso_dsmc` and :mod:`controllers.pd`, written operation for
operation in the same order so that a batch of copies reproduces a single run (tested to
1e-9). State and reference arrive as :class:`quadsim.types.VehicleState` and
:class:`quadsim.types.ReferenceSample` whose fields are arrays of shape (N,) (a reference may
also hold plain floats, shared by every vehicle); gains may differ per vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controllers.base import ControllerOutput
from controllers.eso_dsmc import EsoDsmcGains
from controllers.filters import filter_coefficients
from controllers.pd import PdGains
from quadsim.types import ReferenceSample, VehicleParams, VehicleState


def _column(gains: Sequence, name: str, axis: int | None = None) -> np.ndarray:
    values = [getattr(g, name) if axis is None else getattr(g, name)[axis] for g in gains]
    return np.array(values, dtype=float)


def _slope(kinds: Sequence[str], layers: np.ndarray) -> np.ndarray:
    # 1/δ for tanh(S/δ), 0 for sgn (as controllers.dsmc does).
    return np.where(np.array([k == "sign" for k in kinds]), 0.0, 1.0 / layers)


def _switch(s: np.ndarray, slope: np.ndarray, any_sign: bool) -> np.ndarray:
    if not any_sign:
        return np.tanh(s * slope)
    return np.where(slope != 0.0, np.tanh(s * slope), np.sign(s))


class _BatchFilter:
    """:class:`controllers.filters.CommandFilter` over N vehicles with per-vehicle ω, ζ."""

    def __init__(self, frequency: np.ndarray, damping: np.ndarray, dt: float):
        coefficients = np.array([filter_coefficients(w, z, dt) for w, z in zip(frequency, damping)])
        self._a11, self._a12, self._b1, self._a21, self._a22, self._b2 = coefficients.T
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        self._x = self._v = None

    def update(self, command: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._x is None:
            self._x, self._v = command.copy(), np.zeros_like(command)
        x, v = self._x, self._v
        self._x = self._a11 * x + self._a12 * v + self._b1 * command
        self._v = self._a21 * x + self._a22 * v + self._b2 * command
        return x, v, (self._v - v) / self.dt


def _invert(ux, uy, uz, yaw):
    # controllers.attitude.invert_thrust_vector, vectorized.
    magnitude = np.sqrt(ux * ux + uy * uy + uz * uz)
    sy, cy = np.sin(yaw), np.cos(yaw)
    safe = np.where(magnitude == 0.0, 1.0, magnitude)
    ratio = (ux * sy - uy * cy) / safe
    roll = np.arcsin(np.minimum(np.maximum(ratio, -1.0), 1.0))  # ufuncs: np.clip's wrapper costs more
    pitch = np.arctan2(ux * cy + uy * sy, uz)
    zero = magnitude == 0.0
    return magnitude, np.where(zero, 0.0, roll), np.where(zero, 0.0, pitch)


class _Observers:
    """:class:`controllers.observer.DisturbanceObserver` on three channels of N vehicles."""

    def __init__(self, gain: np.ndarray, damping_rate: np.ndarray, enabled: np.ndarray, dt: float):
        self.gain, self.damping_rate, self.enabled, self.dt = gain, damping_rate, enabled, dt
        self.any, self.all = bool(enabled.any()), bool(enabled.all())
        self.mu = np.zeros_like(gain)

    def reset(self) -> None:
        self.mu = np.zeros_like(self.gain)

    def compensate_all(self, rate: np.ndarray, control: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The three channels at once: ``rate`` and ``control`` have shape (3, N)."""
        if not self.any:
            return control, np.full_like(control, np.nan)
        n = self.gain
        d_hat = self.mu + n * rate
        u = control - d_hat
        self.mu = self.mu + self.dt * n * (self.damping_rate * rate - u - d_hat)
        if self.all:
            return u, d_hat
        self.mu = np.where(self.enabled, self.mu, 0.0)
        return np.where(self.enabled, u, control), np.where(self.enabled, d_hat, np.nan)


class _BatchLaw:
    """What both batched laws share: attitude observers, desired-angle filters, reset."""

    def _observers_and_filters(self, gains: Sequence, damping_rate: np.ndarray, dt: float) -> None:
        self._observers = _Observers(np.array([_column(gains, "observer_gain", i) for i in range(3)]), damping_rate,
                                     np.array([x.observer for x in gains]), dt)  # fmt: skip
        frequency, damping = _column(gains, "filter_frequency"), _column(gains, "filter_damping")
        self._filters = (_BatchFilter(frequency, damping, dt), _BatchFilter(frequency, damping, dt))

    def reset(self) -> None:
        """Clear observers and filters."""
        self._observers.reset()
        for f in self._filters:
            f.reset()


class BatchEsoDsmcController(_BatchLaw):
    """ESO + dual-power SMC (and DSMC) over N vehicles; see :class:`controllers.eso_dsmc.EsoDsmcController`.

    Args:
      gains: one :class:`EsoDsmcGains` per vehicle.
      params: nominal model, shared.
      dt: control period, s.
    """

    def __init__(self, gains: Sequence[EsoDsmcGains], params: VehicleParams, dt: float):
        self.n, self.params, self.dt = len(gains), params, dt
        g = gains
        self._c = np.array([_column(g, "position_surface", i) for i in range(3)])
        self._eps = np.array([_column(g, "position_epsilon", i) for i in range(3)])
        self._eta = np.array([_column(g, "position_eta", i) for i in range(3)])
        self._k = np.array(params.translational_damping_rate)[:, None] * np.ones((3, self.n))
        self._pslope = _slope([x.position_switching for x in g], _column(g, "position_boundary_layer"))[None, :]
        self._ca = np.array([_column(g, "attitude_surface", i) for i in range(3)])
        self._alpha = np.array([_column(g, "attitude_alpha", i) for i in range(3)])
        self._beta = np.array([_column(g, "attitude_beta", i) for i in range(3)])
        self._k1 = np.array([_column(g, "attitude_k1", i) for i in range(3)])
        self._k2 = np.array([_column(g, "attitude_k2", i) for i in range(3)])
        self._aeps = np.array([_column(g, "attitude_epsilon", i) for i in range(3)])
        self._aeta = np.array([_column(g, "attitude_eta", i) for i in range(3)])
        self._dual = np.array([x.attitude_reaching_law == "dual-power" for x in g])[None, :]
        self._slope = _slope([x.switching for x in g], _column(g, "boundary_layer"))[None, :]
        self._pslope_sign, self._slope_sign = bool((self._pslope == 0).any()), bool((self._slope == 0).any())
        self._all_dual = bool(self._dual.all())
        self._a = np.array(params.rotational_damping_rate)[:, None] * np.ones((3, self.n))
        self._observers_and_filters(g, self._a, dt)

    def update(self, t: float, state: VehicleState, ref: ReferenceSample) -> ControllerOutput:
        """Commands for every vehicle; the output's fields are arrays of shape (N,).

        Rows of the (3, N) arrays are the x, y, z axes (position loop) and the roll, pitch, yaw
        channels (attitude loop); every element sees the scalar law's operations in its order.
        """
        n = self.n
        # Position loop, exponential reaching law (e = p − p_d), all three axes at once.
        position = np.array([state.x, state.y, state.z])
        velocity = np.array([state.vx, state.vy, state.vz])
        error = position - _rows(ref.x, ref.y, ref.z, n)
        error_rate = velocity - _rows(ref.vx, ref.vy, ref.vz, n)
        c = self._c
        s_p = c * error + error_rate
        sw = _switch(s_p, self._pslope, self._pslope_sign)
        u = -c * error_rate + self._k * velocity + _rows(ref.ax, ref.ay, ref.az, n) - self._eps * s_p - self._eta * sw
        uz = u[2] + self.params.gravity
        yaw_d = ref.yaw + np.zeros(n)
        collective, roll_cmd, pitch_cmd = _invert(u[0], u[1], uz, yaw_d)
        roll_d, droll_d, ddroll_d = self._filters[0].update(roll_cmd)
        pitch_d, dpitch_d, ddpitch_d = self._filters[1].update(pitch_cmd)

        # Attitude loop (E = Θ_d − Θ), the three channels at once.
        angle_d = np.array([roll_d, pitch_d, yaw_d])
        rate_d = np.array([droll_d, dpitch_d, ref.yaw_rate + np.zeros(n)])
        acc_d = np.array([ddroll_d, ddpitch_d, ref.yaw_acceleration + np.zeros(n)])
        angle = np.array([state.roll, state.pitch, state.yaw])
        rate = np.array([state.roll_rate, state.pitch_rate, state.yaw_rate])
        e_rate = rate_d - rate
        s_a = self._ca * (angle_d - angle) + e_rate
        sw = _switch(s_a, self._slope, self._slope_sign)
        magnitude = np.abs(s_a)
        dual = (self._alpha * magnitude**self._k1 + self._beta * magnitude**self._k2) * sw
        reach = dual if self._all_dual else np.where(self._dual, dual, self._aeps * s_a + self._aeta * sw)
        ua = self._ca * e_rate + self._a * rate + acc_d + reach
        ua, d_hat = self._observers.compensate_all(rate, ua)
        ix, iy, iz = self.params.inertia
        return ControllerOutput(self.params.mass * collective, ix * ua[0], iy * ua[1], iz * ua[2], roll_d, pitch_d,
                                yaw_d, d_hat[0], d_hat[1], d_hat[2], s_p[0], s_p[1], s_p[2], s_a[0], s_a[1],
                                s_a[2])  # fmt: skip


def _rows(a, b, c, n: int) -> np.ndarray:
    # Reference components: floats shared by all vehicles, or arrays of shape (N,).
    return np.array([a + np.zeros(n), b + np.zeros(n), c + np.zeros(n)])


class BatchPdController(_BatchLaw):
    """The PD baseline over N vehicles; see :class:`controllers.pd.PdController`."""

    def __init__(self, gains: Sequence[PdGains], params: VehicleParams, dt: float):
        self.n, self.params, self.dt = len(gains), params, dt
        g = gains
        self._kp = np.array([_column(g, "position_kp", i) for i in range(3)])
        self._kd = np.array([_column(g, "position_kd", i) for i in range(3)])
        self._akp = np.array([_column(g, "attitude_kp", i) for i in range(3)])
        self._akd = np.array([_column(g, "attitude_kd", i) for i in range(3)])
        self._observers_and_filters(g, np.array(params.rotational_damping_rate)[:, None] * np.ones((3, self.n)), dt)

    def update(self, t: float, state: VehicleState, ref: ReferenceSample) -> ControllerOutput:
        """Commands for every vehicle; the output's fields are arrays of shape (N,)."""
        kp, kd = self._kp, self._kd
        ux = ref.ax - kp[0] * (state.x - ref.x) - kd[0] * (state.vx - ref.vx)
        uy = ref.ay - kp[1] * (state.y - ref.y) - kd[1] * (state.vy - ref.vy)
        uz = ref.az + self.params.gravity - kp[2] * (state.z - ref.z) - kd[2] * (state.vz - ref.vz)
        collective, roll_cmd, pitch_cmd = _invert(ux, uy, uz, ref.yaw + np.zeros(self.n))
        roll_d, droll_d, _ = self._filters[0].update(roll_cmd)
        pitch_d, dpitch_d, _ = self._filters[1].update(pitch_cmd)
        angle_d = np.array([roll_d, pitch_d, ref.yaw + np.zeros(self.n)])
        rate_d = np.array([droll_d, dpitch_d, ref.yaw_rate + np.zeros(self.n)])
        angle = np.array([state.roll, state.pitch, state.yaw])
        rate = np.array([state.roll_rate, state.pitch_rate, state.yaw_rate])
        u, d_hat = self._observers.compensate_all(rate, self._akp * (angle_d - angle) + self._akd * (rate_d - rate))
        ix, iy, iz = self.params.inertia
        nan = np.full(self.n, np.nan)
        return ControllerOutput(self.params.mass * collective, ix * u[0], iy * u[1], iz * u[2], roll_d, pitch_d,
                                ref.yaw + np.zeros(self.n), *d_hat, nan, nan, nan, nan, nan, nan)  # fmt: skip


BATCH_CONTROLLERS = {"eso-dsmc": BatchEsoDsmcController, "dsmc": BatchEsoDsmcController, "pd": BatchPdController}
