"""Reference trajectories: desired position and yaw with exact derivatives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from quadsim.world.expressions import Expression, parse_expression


@dataclass(frozen=True, slots=True)
class ReferenceTrajectory:
    """A reference sampled on a time grid.

    Attributes:
      time: sample times, s, shape (n,).
      position, velocity, acceleration: desired position and its derivatives, world frame,
        m, m/s, m/s², shape (n, 3).
      yaw, yaw_rate, yaw_acceleration: desired yaw and its derivatives, rad, rad/s, rad/s², shape (n,).
    """

    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acceleration: np.ndarray

    def rows(self) -> list[list[float]]:
        """One list of 12 floats per sample, in :class:`quadsim.types.ReferenceSample` field order."""
        stacked = np.column_stack(
            [self.position, self.velocity, self.acceleration, self.yaw, self.yaw_rate, self.yaw_acceleration]
        )
        return stacked.tolist()


class Reference(Protocol):
    """A desired trajectory that can be sampled, with derivatives, on any time grid."""

    def sample(self, time: np.ndarray) -> ReferenceTrajectory:
        """Sample the reference at ``time`` (s, shape (n,))."""


@dataclass(frozen=True)
class ExpressionReference:
    """A reference whose x, y, z (m) and yaw (rad) are expressions of t.

    Attributes:
      x, y, z: desired position in the world frame, m.
      yaw: desired yaw, rad.
    """

    x: Expression
    y: Expression
    z: Expression
    yaw: Expression

    @classmethod
    def from_text(cls, x: str = "0", y: str = "0", z: str = "0", yaw: str = "0") -> ExpressionReference:
        """Build from expression strings (see :mod:`quadsim.world.expressions`)."""
        return cls(*(parse_expression(s) for s in (x, y, z, yaw)))

    def sample(self, time: np.ndarray) -> ReferenceTrajectory:
        """Sample the reference and its exact derivatives at ``time`` (s, shape (n,))."""
        jets = [e.evaluate(time) for e in (self.x, self.y, self.z)]
        yaw = self.yaw.evaluate(time)
        return ReferenceTrajectory(
            time=np.asarray(time, dtype=float),
            position=np.column_stack([j[0] for j in jets]),
            velocity=np.column_stack([j[1] for j in jets]),
            acceleration=np.column_stack([j[2] for j in jets]),
            yaw=yaw[0].copy(),
            yaw_rate=yaw[1].copy(),
            yaw_acceleration=yaw[2].copy(),
        )


@dataclass(frozen=True)
class WaypointReference:
    """A path through timed waypoints, smooth to the second derivative, with yaw as an expression.

    Between consecutive waypoints the position is a quintic Hermite polynomial: it passes through
    both with the velocities of a Catmull-Rom spline ((p_{i+1} − p_{i−1})/(t_{i+1} − t_{i−1}); zero
    at the first and last) and zero acceleration at each, so velocity and acceleration are
    continuous and exact. Before the first time and after the last the vehicle holds position.

    Attributes:
      times: waypoint times, s, increasing, shape (k,).
      points: waypoint positions, world frame, m, shape (k, 3).
      yaw: desired yaw, an expression of t, rad.
    """

    times: tuple[float, ...]
    points: tuple[tuple[float, float, float], ...]
    yaw: Expression

    def sample(self, time: np.ndarray) -> ReferenceTrajectory:
        """Sample the path and its exact derivatives at ``time`` (s, shape (n,))."""
        t = np.asarray(time, dtype=float)
        knots = np.asarray(self.times)
        points = np.asarray(self.points)
        velocities = np.zeros_like(points)
        velocities[1:-1] = (points[2:] - points[:-2]) / (knots[2:] - knots[:-2])[:, None]
        clamped = np.clip(t, knots[0], knots[-1])
        segment = np.clip(np.searchsorted(knots, clamped, side="right") - 1, 0, len(knots) - 2)
        t0, t1 = knots[segment], knots[segment + 1]
        h = (t1 - t0)[:, None]
        u = ((clamped - t0) / (t1 - t0))[:, None]
        p0, p1 = points[segment], points[segment + 1]
        v0, v1 = velocities[segment] * h, velocities[segment + 1] * h  # per unit of u
        # Quintic Hermite basis with zero end accelerations: value, first and second derivative in u.
        u2, u3, u4, u5 = u * u, u**3, u**4, u**5
        h00 = 1 - 10 * u3 + 15 * u4 - 6 * u5
        h10 = u - 6 * u3 + 8 * u4 - 3 * u5
        h01 = 10 * u3 - 15 * u4 + 6 * u5
        h11 = -4 * u3 + 7 * u4 - 3 * u5
        d00, d10 = -30 * u2 + 60 * u3 - 30 * u4, 1 - 18 * u2 + 32 * u3 - 15 * u4
        d01, d11 = 30 * u2 - 60 * u3 + 30 * u4, -12 * u2 + 28 * u3 - 15 * u4
        e00, e10 = -60 * u + 180 * u2 - 120 * u3, -36 * u + 96 * u2 - 60 * u3
        e01, e11 = 60 * u - 180 * u2 + 120 * u3, -24 * u + 84 * u2 - 60 * u3
        inside = ((t >= knots[0]) & (t <= knots[-1]))[:, None]
        position = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
        velocity = np.where(inside, (d00 * p0 + d10 * v0 + d01 * p1 + d11 * v1) / h, 0.0)
        acceleration = np.where(inside, (e00 * p0 + e10 * v0 + e01 * p1 + e11 * v1) / (h * h), 0.0)
        yaw = self.yaw.evaluate(t)
        return ReferenceTrajectory(time=t, position=position, velocity=velocity, acceleration=acceleration,
                                   yaw=yaw[0].copy(), yaw_rate=yaw[1].copy(),
                                   yaw_acceleration=yaw[2].copy())  # fmt: skip
