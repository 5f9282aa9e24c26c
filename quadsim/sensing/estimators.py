"""Estimators: the state a controller sees, made from the sensors' measurements.

``none`` passes the measurements straight through: position and attitude are the latest fix,
body rates the gyro's, and the velocity a first-order low-pass (time constant
``VELOCITY_FILTER``) of the fixes' finite differences. ``kalman`` is what a flight stack does
with motion capture and an IMU: a complementary filter for attitude (the gyro integrated, pulled
towards each attitude fix with time constant ``ATTITUDE_FILTER``) and, per world axis, a
two-state Kalman filter for position and velocity whose prediction uses the accelerometer
(rotated by the estimated attitude, gravity added) and whose update is the position fix. The
three axes share one covariance: they have the same noise and the same fixes.

Each estimator runs inside a :class:`SensingStage`, which also makes the measurements
(:mod:`quadsim.sensing.sensors`) and delays them. The stage has a scalar form for one vehicle
(:meth:`SensingStage.measure`, plain floats) and a vectorized form for N
(:meth:`SensingStage.measure_many`, arrays over vehicles), written alike and pinned equal by
``tests/test_sensing.py``. The vehicles of one stage share the estimator, the latency and the fix
rate (a campaign groups its samples so); their noise levels may differ.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from quadsim.rotations import (
    body_rates_to_euler_rates,
    body_rates_to_euler_rates_array,
    euler_to_quat,
    euler_to_quat_array,
)
from quadsim.sensing.sensors import SensorConfig, fix_period
from quadsim.types import VehicleState

ESTIMATORS = ("none", "kalman")
VELOCITY_FILTER = 0.02  # s: low-pass of the fixes' finite differences (``none``)
ATTITUDE_FILTER = 0.2  # s: how fast the complementary filter trusts an attitude fix (``kalman``)
_new_tuple = tuple.__new__
_STATE_WIDTH = len(VehicleState._fields)


def stage_key(config: SensorConfig) -> tuple[int, float | None]:
    """What the vehicles of one vectorized stage must share of their sensors: the latency and the fix rate."""
    return (config.latency, config.mocap_rate)


class SensingStage:
    """Sensors, latency and an estimator for one vehicle or N.

    Args:
      configs: each vehicle's sensors (one for a single vehicle); they share the latency and fix rate.
      estimator: ``"none"`` or ``"kalman"``.
      control_period: s.
      gravity: m/s².
    """

    def __init__(self, configs: SensorConfig | Sequence[SensorConfig], estimator: str, control_period: float,
                 gravity: float):  # fmt: skip
        group = [configs] if isinstance(configs, SensorConfig) else list(configs)
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {estimator!r}; use one of {', '.join(ESTIMATORS)}")
        if len({stage_key(c) for c in group}) > 1:
            raise ValueError("the vehicles of one sensing stage must share the latency and the mocap rate")
        self.n = len(group)
        self.kalman, self.dt, self.g = estimator == "kalman", control_period, gravity
        self.latency = group[0].latency
        self.period = fix_period(group[0], control_period)
        self.velocity_gain = 1.0 - math.exp(-self.period * control_period / VELOCITY_FILTER)
        self.attitude_gain = 1.0 - math.exp(-self.period * control_period / ATTITUDE_FILTER)
        position_noise = np.array([c.position_noise for c in group])
        accelerometer_noise = np.array([c.accelerometer_noise for c in group])
        self._fix_variance = np.maximum(position_noise**2, 1e-12)  # (N,)
        # Process noise of [p, v] over one tick from the accelerometer's white noise.
        q = np.maximum(accelerometer_noise**2, 1e-8)
        dt = control_period
        self._q = (q * dt**4 / 4, q * dt**3 / 2, q * dt * dt)  # (N,) each
        self.fix_variance = float(self._fix_variance[0])
        self.q = tuple(float(v[0]) for v in self._q)

    # -- one vehicle ----------------------------------------------------------------------
    def reset(self, state: VehicleState) -> None:
        """Start from the true initial state (the estimator is initialized on it); fields floats or (N,).

        Both forms start: the scalar one from vehicle 0, the vectorized one from every vehicle.
        """
        n = self.n
        rows = np.array([np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in state])  # (19, N)
        # A measurement as it waits in the delay line: fix (position, attitude), gyro, accelerometer.
        first = np.empty((12, n))
        first[0:3], first[3:6], first[6:9] = rows[0:3], rows[13:16], rows[10:13]
        first[9:12] = np.array([[0.0], [0.0], [self.g]])
        # Vectorized form.
        self._ring = np.repeat(first[None], self.latency + 1, axis=0)  # (latency + 1, 12, N)
        self._k = 0
        self._bias = np.zeros((3, n))
        self._velocity_true = rows[3:6].copy()
        self._fix = first[0:6].copy()
        self._last_fix_position = first[0:3].copy()
        self._velocity = rows[3:6].copy()
        self._position = first[0:3].copy()
        self._attitude = first[3:6].copy()
        self._covariance = [np.full(n, 1e-6), np.zeros(n), np.full(n, 1e-6)]
        # Scalar form, vehicle 0.
        entry = tuple(first[:, 0].tolist())
        self.k = 0
        self.bias = [0.0, 0.0, 0.0]
        self.previous_velocity = tuple(rows[3:6, 0].tolist())
        self.fix = entry[0:6]
        self.delay: deque = deque([entry] * (self.latency + 1), maxlen=self.latency + 1)
        self.last_fix_position = entry[0:3]
        self.velocity = list(self.previous_velocity)
        self.position = list(entry[0:3])
        self.attitude = list(entry[3:6])
        self.covariance = [1e-6, 0.0, 1e-6]  # P11, P12, P22, shared by the three axes

    def measure(self, state: VehicleState, noise: Sequence[float]) -> VehicleState:
        """What vehicle 0's controller sees this tick, from its true state and this tick's noise (15 values)."""
        x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw = state[0:16]
        dt = self.dt
        # Accelerometer: specific force (a − g) in body axes, a from the true velocity's change.
        pvx, pvy, pvz = self.previous_velocity
        fx, fy, fz = (vx - pvx) / dt, (vy - pvy) / dt, (vz - pvz) / dt + self.g
        self.previous_velocity = (vx, vy, vz)
        # Body = Rᵀ·world, R written out for the unit quaternion.
        ax = (1 - 2 * (qy * qy + qz * qz)) * fx + 2 * (qx * qy + qw * qz) * fy + 2 * (qx * qz - qw * qy) * fz
        ay = 2 * (qx * qy - qw * qz) * fx + (1 - 2 * (qx * qx + qz * qz)) * fy + 2 * (qy * qz + qw * qx) * fz
        az = 2 * (qx * qz + qw * qy) * fx + 2 * (qy * qz - qw * qx) * fy + (1 - 2 * (qx * qx + qy * qy)) * fz
        b = self.bias
        gyro = (wx + b[0] + noise[6], wy + b[1] + noise[7], wz + b[2] + noise[8])
        b[0] += noise[9]
        b[1] += noise[10]
        b[2] += noise[11]
        if self.k % self.period == 0:
            self.fix = (x + noise[0], y + noise[1], z + noise[2], roll + noise[3], pitch + noise[4], yaw + noise[5])
        self.k += 1
        self.delay.append((*self.fix, *gyro, ax + noise[12], ay + noise[13], az + noise[14]))
        # The entry of ``latency`` ticks ago; before the first arrives, the initial fix, every tick.
        late = self.k - 1 - self.latency
        return self._estimate(late < 0 or late % self.period == 0, *self.delay[0])

    def _estimate(self, new_fix, px, py, pz, roll, pitch, yaw, gx, gy, gz, ax, ay, az) -> VehicleState:
        dt = self.dt
        if not self.kalman:
            if new_fix:
                lx, ly, lz = self.last_fix_position
                span = self.period * dt
                v, k = self.velocity, self.velocity_gain
                v[0] += k * ((px - lx) / span - v[0])
                v[1] += k * ((py - ly) / span - v[1])
                v[2] += k * ((pz - lz) / span - v[2])
                self.last_fix_position = (px, py, pz)
                self.attitude = [roll, pitch, yaw]
                self.position = [px, py, pz]
            x, y, z = self.position
            vx, vy, vz = self.velocity
            r, p, w = self.attitude
            dr, dp, dw = body_rates_to_euler_rates(r, p, gx, gy, gz)
        else:
            # Attitude: the gyro integrated, pulled towards the fix.
            r, p, w = self.attitude
            dr, dp, dw = body_rates_to_euler_rates(r, p, gx, gy, gz)
            r, p, w = r + dr * dt, p + dp * dt, w + dw * dt
            if new_fix:
                k = self.attitude_gain
                r, p, w = r + k * (roll - r), p + k * (pitch - p), w + k * (yaw - w)
            self.attitude = [r, p, w]
            # Accelerometer to world with the estimated attitude (ZYX), gravity added back.
            sr, cr, sp, cp, sw, cw = math.sin(r), math.cos(r), math.sin(p), math.cos(p), math.sin(w), math.cos(w)
            acc_x = cw * cp * ax + (cw * sp * sr - sw * cr) * ay + (cw * sp * cr + sw * sr) * az
            acc_y = sw * cp * ax + (sw * sp * sr + cw * cr) * ay + (sw * sp * cr - cw * sr) * az
            acc_z = -sp * ax + cp * sr * ay + cp * cr * az - self.g
            # Position and velocity: predict with the accelerometer, correct with the fix.
            (x, y, z), (vx, vy, vz) = self.position, self.velocity
            half = 0.5 * dt * dt
            x, y, z = x + (vx * dt + acc_x * half), y + (vy * dt + acc_y * half), z + (vz * dt + acc_z * half)
            vx, vy, vz = vx + acc_x * dt, vy + acc_y * dt, vz + acc_z * dt
            p11, p12, p22 = self.covariance
            q11, q12, q22 = self.q
            p11, p12, p22 = p11 + dt * (2 * p12 + dt * p22) + q11, p12 + dt * p22 + q12, p22 + q22
            if new_fix:
                s = p11 + self.fix_variance
                k1, k2 = p11 / s, p12 / s
                ix, iy, iz = px - x, py - y, pz - z
                x, y, z = x + k1 * ix, y + k1 * iy, z + k1 * iz
                vx, vy, vz = vx + k2 * ix, vy + k2 * iy, vz + k2 * iz
                p11, p12, p22 = (1 - k1) * p11, (1 - k1) * p12, p22 - k2 * p12
            self.covariance = [p11, p12, p22]
            self.position, self.velocity = [x, y, z], [vx, vy, vz]
            # The Euler rates of the estimate, from the sines and cosines just taken
            # (:func:`quadsim.rotations.body_rates_to_euler_rates` in its order of operations).
            across = sr * gy + cr * gz
            dr, dp, dw = gx + across * (sp / cp), cr * gy - sr * gz, across / cp
        qw, qx, qy, qz = euler_to_quat(r, p, w)
        return _new_tuple(VehicleState, (x, y, z, vx, vy, vz, qw, qx, qy, qz, gx, gy, gz, r, p, w, dr, dp, dw))

    # -- N vehicles -----------------------------------------------------------------------
    def measure_many(self, state: VehicleState, noise: np.ndarray, out: np.ndarray) -> VehicleState:
        """What every controller sees this tick, written into ``out``.

        Args:
          state: the true states, fields of shape (N,).
          noise: this tick's noise, shape (N, 15) (columns as :data:`quadsim.sensing.sensors.N_DRAWS`).
          out: where the estimate goes, shape (19, N).

        Returns:
          the estimate, whose fields are the rows of ``out``.
        """
        x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw = state[0:16]
        noise = noise.T  # (15, N)
        dt = self.dt
        slot = self._ring[self._k % (self.latency + 1)]
        # Accelerometer: as in :meth:`measure`.
        pv = self._velocity_true
        fx, fy, fz = (vx - pv[0]) / dt, (vy - pv[1]) / dt, (vz - pv[2]) / dt + self.g
        pv[0], pv[1], pv[2] = vx, vy, vz
        slot[9] = (1 - 2 * (qy * qy + qz * qz)) * fx + 2 * (qx * qy + qw * qz) * fy + 2 * (qx * qz - qw * qy) * fz
        slot[10] = 2 * (qx * qy - qw * qz) * fx + (1 - 2 * (qx * qx + qz * qz)) * fy + 2 * (qy * qz + qw * qx) * fz
        slot[11] = 2 * (qx * qz + qw * qy) * fx + 2 * (qy * qz - qw * qx) * fy + (1 - 2 * (qx * qx + qy * qy)) * fz
        slot[9:12] += noise[12:15]
        b = self._bias
        slot[6], slot[7], slot[8] = wx + b[0] + noise[6], wy + b[1] + noise[7], wz + b[2] + noise[8]
        b += noise[9:12]
        if self._k % self.period == 0:
            fix = self._fix
            fix[0], fix[1], fix[2] = x + noise[0], y + noise[1], z + noise[2]
            fix[3], fix[4], fix[5] = roll + noise[3], pitch + noise[4], yaw + noise[5]
        slot[0:6] = self._fix
        self._k += 1
        late = self._k - 1 - self.latency
        return self._estimate_many(late < 0 or late % self.period == 0,
                                   self._ring[self._k % (self.latency + 1)], out)  # fmt: skip

    def _estimate_many(self, new_fix: bool, entry: np.ndarray, out: np.ndarray) -> VehicleState:
        roll, pitch, yaw, gx, gy, gz, ax, ay, az = entry[3:12]
        dt = self.dt
        position, velocity, attitude = self._position, self._velocity, self._attitude
        if not self.kalman:
            if new_fix:
                last, span, k = self._last_fix_position, self.period * dt, self.velocity_gain
                velocity += k * ((entry[0:3] - last) / span - velocity)
                last[:] = entry[0:3]
                attitude[:] = entry[3:6]
                position[:] = entry[0:3]
        else:
            r, p, w = attitude
            dr, dp, dw = body_rates_to_euler_rates_array(r, p, gx, gy, gz)
            r, p, w = r + dr * dt, p + dp * dt, w + dw * dt
            if new_fix:
                k = self.attitude_gain
                r, p, w = r + k * (roll - r), p + k * (pitch - p), w + k * (yaw - w)
            attitude[0], attitude[1], attitude[2] = r, p, w
            sr, cr, sp, cp, sw, cw = np.sin(r), np.cos(r), np.sin(p), np.cos(p), np.sin(w), np.cos(w)
            acc = np.array([
                cw * cp * ax + (cw * sp * sr - sw * cr) * ay + (cw * sp * cr + sw * sr) * az,
                sw * cp * ax + (sw * sp * sr + cw * cr) * ay + (sw * sp * cr - cw * sr) * az,
                -sp * ax + cp * sr * ay + cp * cr * az - self.g,
            ])  # fmt: skip
            position += velocity * dt + acc * (0.5 * dt * dt)
            velocity += acc * dt
            p11, p12, p22 = self._covariance
            q11, q12, q22 = self._q
            p11, p12, p22 = p11 + dt * (2 * p12 + dt * p22) + q11, p12 + dt * p22 + q12, p22 + q22
            if new_fix:
                s = p11 + self._fix_variance
                k1, k2 = p11 / s, p12 / s
                innovation = entry[0:3] - position
                position += k1 * innovation
                velocity += k2 * innovation
                p11, p12, p22 = (1 - k1) * p11, (1 - k1) * p12, p22 - k2 * p12
            self._covariance = [p11, p12, p22]
            across = sr * gy + cr * gz  # the estimate's Euler rates, as in :meth:`_estimate`
            out[16], out[17], out[18] = gx + across * (sp / cp), cr * gy - sr * gz, across / cp
        if not self.kalman:
            out[16:19] = body_rates_to_euler_rates_array(attitude[0], attitude[1], gx, gy, gz)
        out[0:3], out[3:6], out[10:13], out[13:16] = position, velocity, entry[6:9], attitude
        out[6:10] = euler_to_quat_array(*attitude)
        return _new_tuple(VehicleState, out)
