"""A conventional cascaded PD baseline: PD position loop, PD attitude loop, no observer by default."""

from __future__ import annotations

from dataclasses import dataclass

from controllers.attitude import invert_thrust_vector
from controllers.base import AttitudeCommandStages, ControllerOutput, non_negative, positive
from quadsim.types import ReferenceSample, VehicleParams, VehicleState

Triple = tuple[float, float, float]


@dataclass(frozen=True)
class PdGains:
    """Gains of :class:`PdController`; triples are (x, y, z) or (roll, pitch, yaw).

    The paper gives no PD gains. Defaults place the position loop at ω = 2 rad/s and
    the attitude loop at ω = 10 rad/s, both critically damped (see ``docs/controllers.md``).

    Attributes:
      position_kp: proportional gain on position error, 1/s².
      position_kd: derivative gain on velocity error, 1/s.
      attitude_kp: proportional gain on attitude error, 1/s².
      attitude_kd: derivative gain on attitude-rate error, 1/s.
      observer: add the paper's disturbance observer to the attitude loop (an ablation).
      observer_gain: n per channel, 1/s, when the observer is on.
      filter_frequency, filter_damping: the desired-angle command filter, rad/s and 1.
    """

    position_kp: Triple = positive((4.0, 4.0, 4.0))
    position_kd: Triple = non_negative((4.0, 4.0, 4.0))
    attitude_kp: Triple = positive((100.0, 100.0, 100.0))
    attitude_kd: Triple = non_negative((20.0, 20.0, 20.0))
    observer: bool = False
    observer_gain: Triple = positive((40.0, 40.0, 40.0))
    filter_frequency: float = positive(50.0)
    filter_damping: float = positive(1.0)


class PdController(AttitudeCommandStages):
    """Cascaded PD with gravity and reference-acceleration feed-forward.

    Position: ``u1 = p̈_d − kp·e − kd·ė + g·e_z``; attitude: ``u = kp·E + kd·Ė`` (minus
    the observer's d̂ if enabled), body moment ``I·u``.

    Args:
      gains: see :class:`PdGains`.
      params: the nominal vehicle model.
      dt: control period, s.
    """

    def __init__(self, gains: PdGains, params: VehicleParams, dt: float):
        self.gains, self.params, self.dt = gains, params, dt
        self._damping = params.rotational_damping_rate
        self._build_stages(gains, self._damping, dt)

    def update(self, t: float, state: VehicleState, ref: ReferenceSample) -> ControllerOutput:
        """Compute thrust and body moments for this tick."""
        g, p = self.gains, self.params
        (kpx, kpy, kpz), (kdx, kdy, kdz) = g.position_kp, g.position_kd
        ux = ref.ax - kpx * (state.x - ref.x) - kdx * (state.vx - ref.vx)
        uy = ref.ay - kpy * (state.y - ref.y) - kdy * (state.vy - ref.vy)
        uz = ref.az + p.gravity - kpz * (state.z - ref.z) - kdz * (state.vz - ref.vz)
        collective, roll_cmd, pitch_cmd = invert_thrust_vector(ux, uy, uz, ref.yaw)
        roll_d, droll_d, _ = self._filters[0].update(roll_cmd)
        pitch_d, dpitch_d, _ = self._filters[1].update(pitch_cmd)
        desired = ((roll_d, droll_d), (pitch_d, dpitch_d), (ref.yaw, ref.yaw_rate))
        angles = (state.roll, state.pitch, state.yaw)
        rates = (state.roll_rate, state.pitch_rate, state.yaw_rate)
        u = [0.0, 0.0, 0.0]
        d_hat = [float("nan")] * 3
        for i in range(3):
            ui = g.attitude_kp[i] * (desired[i][0] - angles[i]) + g.attitude_kd[i] * (desired[i][1] - rates[i])
            if g.observer:
                ui, d_hat[i] = self._observers[i].compensate(rates[i], ui)
            u[i] = ui
        ix, iy, iz = p.inertia
        return ControllerOutput(p.mass * collective, ix * u[0], iy * u[1], iz * u[2], roll_d, pitch_d, ref.yaw, *d_hat)
