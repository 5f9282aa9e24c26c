"""The plants: MuJoCo (a full rigid body per vehicle) and the paper's own equations, for 1 or N vehicles.

Both take the body wrench the rotors make (collective thrust along body z and body moments; see
:mod:`quadsim.vehicle.rotors`) and the world each physics step, and give back the true state. The
world is the disturbance, the paper's angular acceleration on the roll, pitch and yaw channels (the
plant applies the body moment I·d with the *simulated* inertia) plus a world-frame force, and the
wind, which acts through the drag on the airspeed v − w. The MuJoCo plant writes the sum into
``xfrc_applied`` (world frame, at the centre of mass) on every step, since MuJoCo keeps that buffer
until it is overwritten.

Each plant has a scalar form of its per-step methods for one vehicle (``read_state``, ``step``,
plain floats: NumPy's per-call cost would dominate a 2 µs step) and a vectorized form for many
(``read_states``, ``step_many``). ``tests/test_plant.py`` pins them equal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import TracebackType
from typing import Protocol

import mujoco
import numpy as np

from quadsim.rotations import body_rates_to_euler_rates, euler_rates_to_body_rates, euler_to_quat, quat_to_euler
from quadsim.types import InitialCondition, VehicleParams, VehicleState
from quadsim.vehicle.model import build_model

_new_tuple = tuple.__new__
TWO_PI = 2.0 * math.pi


class Plant(Protocol):
    """What the engine needs from the simulated vehicles (N of them; N = 1 for a single run)."""

    n: int
    timestep: float
    params: list[VehicleParams]
    warnings: list[str]

    def reset(self, initial: Sequence[InitialCondition]) -> None:
        """Put every vehicle in its initial condition at t = 0."""

    def read_state(self) -> VehicleState:
        """The state of vehicle 0 as floats (one-vehicle plants)."""

    def read_states(self) -> VehicleState:
        """Every vehicle's state; the fields are arrays of shape (N,)."""

    def read_position(self) -> list[float]:
        """Vehicle 0's centre of mass x, y, z, world, m (what a wind that depends on position needs)."""

    def positions(self) -> np.ndarray:
        """Every vehicle's centre of mass, world, m, shape (N, 3): a view, valid until the next step."""

    def step(self, thrust: float, mx: float, my: float, mz: float, world: Sequence[float]) -> None:
        """One physics step of vehicle 0 under the rotors' wrench (thrust along body z, N; body moments,
        N·m) and the world (9 values: disturbance roll, pitch, yaw rad/s² about body axes; force x, y, z
        N in world axes; wind x, y, z m/s in world axes)."""

    def step_many(self, wrench: np.ndarray, world: np.ndarray) -> None:
        """One physics step of every vehicle: wrench (N, 4) N and N·m, world (N, 9) as in :meth:`step`."""

    def hold(self, vehicles: np.ndarray) -> None:
        """Freeze the vehicles of a boolean mask (N,) so that they cannot disturb the others."""

    def set_mass(self, vehicle: int, mass: float) -> None:
        """Change a vehicle's simulated mass (kg) from the next step on."""


class MujocoPlant:
    """N vehicles, each a free rigid body with the MJCF's mass, inertia and drag, in one MuJoCo model.

    The drag is the MJCF's: ``−K·v`` on world-axis velocity and ``−c·ω`` on body rates, evaluated at
    the start of each step, as MuJoCo's affine-bias drag actuators do.

    A context manager: inside ``with``, MuJoCo's warnings are collected in :attr:`warnings`
    (and no ``MUJOCO_LOG.TXT`` is written); MuJoCo's automatic reset is off, so a vehicle that
    goes unstable keeps its (non-finite) state for the engine's limits to report.

    Args:
      params: the simulated parameters of each vehicle.
      timestep: physics step, s.
      integrator: a ``mujoco.mjtIntegrator`` value.

    Attributes:
      model, data: the MuJoCo model and data (read-only use outside this class).
      n: number of vehicles.
      params: as given.
      timestep: s.
      warnings: MuJoCo's warnings since the last reset.
    """

    def __init__(self, params: Sequence[VehicleParams], timestep: float,
                 integrator: int = int(mujoco.mjtIntegrator.mjINT_EULER)):  # fmt: skip
        self.params = list(params)
        self.n = n = len(self.params)
        self.timestep = timestep
        self.model = build_model(self.params, timestep, integrator)
        self.data = mujoco.MjData(self.model)
        self._inertia = np.array([p.inertia for p in self.params])  # (N, 3)
        self._inertia0 = self.params[0].inertia
        self._k_lin = np.array([p.translational_drag for p in self.params])  # (N, 3), world axes
        self._k_rot = np.array([p.rotational_drag for p in self.params])  # (N, 3), body axes
        self._k_quad = np.array([p.parasitic_drag for p in self.params])  # (N, 3), world axes
        self._quadratic = bool(self._k_quad.any())
        self._drag0 = (*self.params[0].translational_drag, *self.params[0].rotational_drag,
                       *self.params[0].parasitic_drag)  # fmt: skip
        self._qpos = self.data.qpos.reshape(n, 7)
        self._qvel = self.data.qvel.reshape(n, 6)
        self._xfrc = self.data.xfrc_applied[1:]
        # Views of vehicle 0, taken once: every attribute access on MjData builds a new array.
        self._q0 = self.data.qpos[0:7]
        self._v0 = self.data.qvel[0:6]
        self._quat0 = self._q0[3:7]
        self._xfrc0 = self.data.xfrc_applied[1]
        self._position0 = self._q0[0:3]
        self._positions = self._qpos[:, 0:3]
        self._yaw = np.zeros(n)
        self._yaw0 = 0.0
        self.warnings: list[str] = []
        self._previous_handler = None
        self._mj_step = mujoco.mj_step

    def __enter__(self) -> MujocoPlant:
        self._previous_handler = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(self.warnings.append)
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        mujoco.set_mju_user_warning(self._previous_handler)

    def reset(self, initial: Sequence[InitialCondition]) -> None:
        """Put each vehicle in its initial condition at t = 0, with no force applied."""
        mujoco.mj_resetData(self.model, self.data)
        for i, ic in enumerate(initial):
            self._qpos[i, 0:3] = ic.position
            self._qpos[i, 3:7] = euler_to_quat(*ic.attitude)
            self._qvel[i, 0:3] = ic.velocity
            self._qvel[i, 3:6] = ic.angular_velocity
        self._yaw = np.array([ic.attitude[2] for ic in initial], dtype=float)
        self._yaw0 = float(self._yaw[0])
        self.warnings.clear()
        mujoco.mj_forward(self.model, self.data)

    # -- one vehicle ----------------------------------------------------------------------
    def read_state(self) -> VehicleState:
        """Vehicle 0's state, from MuJoCo's qpos and qvel, with yaw unwrapped."""
        x, y, z, qw, qx, qy, qz = self._q0.tolist()
        vx, vy, vz, wx, wy, wz = self._v0.tolist()
        roll, pitch, yaw = quat_to_euler(qw, qx, qy, qz)
        previous = self._yaw0
        yaw = self._yaw0 = yaw - TWO_PI * round((yaw - previous) / TWO_PI) if yaw == yaw else yaw
        roll_rate, pitch_rate, yaw_rate = body_rates_to_euler_rates(roll, pitch, wx, wy, wz)
        # tuple.__new__ skips the NamedTuple's Python-level __new__: half the cost per tick.
        return _new_tuple(VehicleState, (x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw,
                                         roll_rate, pitch_rate, yaw_rate))  # fmt: skip

    def read_position(self) -> list[float]:
        """Vehicle 0's centre of mass x, y, z, world, m."""
        return self._position0.tolist()

    def step(self, thrust: float, mx: float, my: float, mz: float, world: Sequence[float]) -> None:
        """One physics step of vehicle 0 under the rotors' wrench and the world (see :class:`Plant`)."""
        roll_acc, pitch_acc, yaw_acc, force_x, force_y, force_z, air_x, air_y, air_z = world
        ix, iy, iz = self._inertia0
        kx, ky, kz, cx, cy, cz, qx, qy, qz = self._drag0
        vx, vy, vz, wx, wy, wz = self._v0.tolist()
        # Body moment: rotors + I·d − c·ω (the MJCF's rotational drag, on body rates).
        tx = mx + ix * roll_acc - cx * wx
        ty = my + iy * pitch_acc - cy * wy
        tz = mz + iz * yaw_acc - cz * wz
        # World force besides thrust: the disturbance, and drag on the airspeed v − w: −K·(v − w), the
        # MJCF's linear drag, and −D·|v − w|·(v − w) per axis, the parasitic drag.
        ax, ay, az = vx - air_x, vy - air_y, vz - air_z
        force_x -= (kx + qx * abs(ax)) * ax
        force_y -= (ky + qy * abs(ay)) * ay
        force_z -= (kz + qz * abs(az)) * az
        w, x, y, z = self._quat0.tolist()
        # World = R(q)·body, R written out for a unit quaternion; thrust is R's third column.
        r02, r12, r22 = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
        xfrc = self._xfrc0
        xfrc[0] = r02 * thrust + force_x
        xfrc[1] = r12 * thrust + force_y
        xfrc[2] = r22 * thrust + force_z
        xfrc[3] = (1 - 2 * (y * y + z * z)) * tx + 2 * (x * y - w * z) * ty + r02 * tz
        xfrc[4] = 2 * (x * y + w * z) * tx + (1 - 2 * (x * x + z * z)) * ty + r12 * tz
        xfrc[5] = 2 * (x * z - w * y) * tx + 2 * (y * z + w * x) * ty + r22 * tz
        self._mj_step(self.model, self.data)

    # -- N vehicles -----------------------------------------------------------------------
    def read_states(self) -> VehicleState:
        """Every vehicle's state; fields of shape (N,), the formulas of :mod:`quadsim.rotations`."""
        x, y, z, qw, qx, qy, qz = self._qpos.T.copy()
        vx, vy, vz, wx, wy, wz = self._qvel.T.copy()
        roll = np.arctan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = np.arcsin(np.minimum(np.maximum(2.0 * (qw * qy - qz * qx), -1.0), 1.0))
        yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        yaw = self._yaw = np.where(yaw == yaw, yaw - TWO_PI * np.round((yaw - self._yaw) / TWO_PI), yaw)
        sr, cr = np.sin(roll), np.cos(roll)
        cp = np.cos(pitch)
        tp = np.sin(pitch) / cp
        roll_rate = wx + (sr * wy + cr * wz) * tp
        pitch_rate = cr * wy - sr * wz
        yaw_rate = (sr * wy + cr * wz) / cp
        return VehicleState(x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw,
                            roll_rate, pitch_rate, yaw_rate)  # fmt: skip

    def positions(self) -> np.ndarray:
        """Every vehicle's centre of mass, world, m, shape (N, 3) (a view of MuJoCo's qpos)."""
        return self._positions

    def step_many(self, wrench: np.ndarray, world: np.ndarray) -> None:
        """One physics step of every vehicle (shapes in :class:`Plant`)."""
        w, x, y, z = self._qpos[:, 3:7].T
        thrust = wrench[:, 0]
        velocity = self._qvel
        tx, ty, tz = (wrench[:, 1:4] + self._inertia * world[:, 0:3] - self._k_rot * velocity[:, 3:6]).T
        airspeed = velocity[:, 0:3] - world[:, 6:9]
        drag = self._k_lin + self._k_quad * np.abs(airspeed) if self._quadratic else self._k_lin
        force = world[:, 3:6] - drag * airspeed
        xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
        r00, r01, r02 = 1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy)
        r10, r11, r12 = 2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx)
        r20, r21, r22 = 2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)
        xfrc = self._xfrc
        xfrc[:, 0] = r02 * thrust + force[:, 0]
        xfrc[:, 1] = r12 * thrust + force[:, 1]
        xfrc[:, 2] = r22 * thrust + force[:, 2]
        xfrc[:, 3] = r00 * tx + r01 * ty + r02 * tz
        xfrc[:, 4] = r10 * tx + r11 * ty + r12 * tz
        xfrc[:, 5] = r20 * tx + r21 * ty + r22 * tz
        mujoco.mj_step(self.model, self.data)

    def hold(self, vehicles: np.ndarray) -> None:
        """Freeze the masked vehicles at the origin, at rest, level (their record has ended)."""
        self._qvel[vehicles] = 0.0
        self._qpos[vehicles] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        self._yaw[vehicles] = 0.0

    def set_mass(self, vehicle: int, mass: float) -> None:
        """Change a vehicle's mass, kg (a payload picked up or dropped)."""
        self.model.body_mass[vehicle + 1] = mass


class IdealPlant:
    """The paper's decoupled model, for N vehicles, integrated with classical RK4.

        ẍ = (T/m)(cφ sθ cψ + sφ sψ) − (K1/m)·ẋ + Fx/m
        ÿ = (T/m)(cφ sθ sψ − sφ cψ) − (K2/m)·ẏ + Fy/m
        z̈ = (T/m)(cφ cθ) − g − (K3/m)·ż + Fz/m
        Θ̈ = M_Θ/I_Θ − (c_Θ/I_Θ)·Θ̇ + d_Θ      for Θ = φ, θ, ψ (roll, pitch, yaw)

    The attitude channels are Euler angles driven directly by the body moments, with no
    gyroscopic coupling and no difference between Euler rates and body rates: what the paper
    simulates. Comparing it with :class:`MujocoPlant` measures what that model leaves out.

    Args:
      params: the simulated parameters of each vehicle.
      timestep: integration step, s.
    """

    def __init__(self, params: Sequence[VehicleParams], timestep: float):
        self.params = list(params)
        self.n = len(self.params)
        self.timestep = timestep
        self.warnings: list[str] = []
        self._mass = np.array([p.mass for p in self.params])[:, None]
        self._inertia = np.array([p.inertia for p in self.params])
        self._gravity = self.params[0].gravity
        self._k_lin = np.array([p.translational_drag for p in self.params])
        self._k_quad = np.array([p.parasitic_drag for p in self.params])
        self._k_rot = np.array([p.rotational_drag for p in self.params]) / self._inertia
        self._x = np.zeros((self.n, 12))  # position, velocity, (roll, pitch, yaw), their rates
        self._thrust = np.zeros(self.n)
        self._moment = np.zeros((self.n, 3))
        self._frozen = np.zeros(self.n, dtype=bool)

    def __enter__(self) -> IdealPlant:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def reset(self, initial: Sequence[InitialCondition]) -> None:
        """Start from the initial conditions (body rates converted to Euler rates) at t = 0."""
        self._x[:] = 0.0
        for i, ic in enumerate(initial):
            roll, pitch, _ = ic.attitude
            self._x[i, 0:3] = ic.position
            self._x[i, 3:6] = ic.velocity
            self._x[i, 6:9] = ic.attitude
            self._x[i, 9:12] = body_rates_to_euler_rates(roll, pitch, *ic.angular_velocity)
        self._frozen[:] = False

    def read_states(self) -> VehicleState:
        """Every vehicle's state; the quaternion and body rates follow from the Euler angles."""
        x, y, z, vx, vy, vz, roll, pitch, yaw, droll, dpitch, dyaw = self._x.T.copy()
        cr, sr = np.cos(roll / 2), np.sin(roll / 2)
        cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
        cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
        qw, qx = cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy
        qy, qz = cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy
        s_r, c_r, s_p, c_p = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
        wx = droll - s_p * dyaw
        wy = c_r * dpitch + s_r * c_p * dyaw
        wz = -s_r * dpitch + c_r * c_p * dyaw
        return VehicleState(x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw, droll, dpitch, dyaw)

    def read_state(self) -> VehicleState:
        """Vehicle 0's state as floats."""
        x, y, z, vx, vy, vz, roll, pitch, yaw, droll, dpitch, dyaw = self._x[0].tolist()
        qw, qx, qy, qz = euler_to_quat(roll, pitch, yaw)
        wx, wy, wz = euler_rates_to_body_rates(roll, pitch, droll, dpitch, dyaw)
        return VehicleState(x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz, roll, pitch, yaw, droll, dpitch, dyaw)

    def read_position(self) -> list[float]:
        """Vehicle 0's centre of mass x, y, z, world, m."""
        return self._x[0, 0:3].tolist()

    def positions(self) -> np.ndarray:
        """Every vehicle's centre of mass, world, m, shape (N, 3) (a view; each step makes a new state)."""
        return self._x[:, 0:3]

    def _derivative(self, x: np.ndarray, angular: np.ndarray, force: np.ndarray, air: np.ndarray) -> np.ndarray:
        roll, pitch, yaw = x[:, 6], x[:, 7], x[:, 8]
        cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
        u1 = (self._thrust / self._mass[:, 0])[:, None]
        direction = np.column_stack([cr * sp * cy + sr * sy, cr * sp * sy - sr * cy, cr * cp])
        airspeed = x[:, 3:6] - air
        drag = (self._k_lin + self._k_quad * np.abs(airspeed)) * airspeed
        acc = u1 * direction - drag / self._mass + force / self._mass
        acc[:, 2] -= self._gravity
        alpha = self._moment / self._inertia - self._k_rot * x[:, 9:12] + angular
        return np.concatenate([x[:, 3:6], acc, x[:, 9:12], alpha], axis=1)

    def step_many(self, wrench: np.ndarray, world: np.ndarray) -> None:
        """One RK4 step of every vehicle (shapes in :class:`Plant`)."""
        self._thrust = wrench[:, 0]
        self._moment = wrench[:, 1:4]
        angular, force, air = world[:, 0:3], world[:, 3:6], world[:, 6:9]
        h, x = self.timestep, self._x
        k1 = self._derivative(x, angular, force, air)
        k2 = self._derivative(x + 0.5 * h * k1, angular, force, air)
        k3 = self._derivative(x + 0.5 * h * k2, angular, force, air)
        k4 = self._derivative(x + h * k3, angular, force, air)
        new = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        if self._frozen.any():
            new[self._frozen] = x[self._frozen]
        self._x = new

    def step(self, thrust: float, mx: float, my: float, mz: float, world: Sequence[float]) -> None:
        """One RK4 step of vehicle 0 (the vectorized step on one row)."""
        self.step_many(np.array([[thrust, mx, my, mz]]), np.asarray(world, dtype=float)[None, :])

    def hold(self, vehicles: np.ndarray) -> None:
        """Freeze the masked vehicles where they are (their record has ended)."""
        self._x[vehicles] = np.nan_to_num(self._x[vehicles])
        self._frozen |= vehicles

    def set_mass(self, vehicle: int, mass: float) -> None:
        """Change a vehicle's mass, kg."""
        self._mass[vehicle, 0] = mass
