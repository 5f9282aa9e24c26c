"""Disturbances: angular accelerations on the attitude channels and forces at the centre of mass.

Every disturbance is sampled on the physics time grid before or during a run and
reaches the plant through one channel: per physics step, an angular acceleration
about body x, y, z (the paper's d_φ, d_θ, d_ψ, rad/s²; the plant turns it into the
body moment I·d) and a world-frame force (N). Windows are half-open, ``(start, end]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from quadsim.world.expressions import Expression


@dataclass(frozen=True, slots=True)
class DisturbanceSamples:
    """A disturbance sampled on a time grid.

    Attributes:
      angular_acceleration: about body x, y, z (roll, pitch, yaw channels), rad/s², shape (n, 3).
      force: at the centre of mass, world frame, N, shape (n, 3).
    """

    angular_acceleration: np.ndarray
    force: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> DisturbanceSamples:
        """No disturbance on ``n`` samples."""
        return cls(np.zeros((n, 3)), np.zeros((n, 3)))


class Disturbance(Protocol):
    """Anything that adds angular acceleration and force as functions of time."""

    def sample(self, time: np.ndarray, out: DisturbanceSamples) -> None:
        """Add this disturbance at ``time`` (s, shape (n,)) into ``out`` (arrays of shape (n, 3))."""


def _window(time: np.ndarray, start: float, end: float) -> np.ndarray:
    return (time > start) & (time <= end)


@dataclass(frozen=True)
class AttitudeDisturbance:
    """The paper's Table 2 kind: angular accelerations on roll, pitch, yaw within ``(start, end]``.

    Attributes:
      start, end: the active window, s.
      roll, pitch, yaw: expressions of t, rad/s², about body x, y, z.
    """

    start: float
    end: float
    roll: Expression
    pitch: Expression
    yaw: Expression

    target = "angular_acceleration"  # what it adds to (see DisturbanceBatch)
    components = ("roll", "pitch", "yaw")

    def sample(self, time: np.ndarray, out: DisturbanceSamples) -> None:
        """Add the angular acceleration inside the window into ``out``."""
        active = _window(time, self.start, self.end)
        if active.any():
            for axis, expr in enumerate((self.roll, self.pitch, self.yaw)):
                out.angular_acceleration[active, axis] += expr.value(time[active])


@dataclass(frozen=True)
class ForceDisturbance:
    """A force at the centre of mass in world axes within ``(start, end]``.

    Attributes:
      start, end: the active window, s.
      x, y, z: expressions of t, N, world frame.
    """

    start: float
    end: float
    x: Expression
    y: Expression
    z: Expression

    target = "force"
    components = ("x", "y", "z")

    def sample(self, time: np.ndarray, out: DisturbanceSamples) -> None:
        """Add the force inside the window into ``out``."""
        active = _window(time, self.start, self.end)
        if active.any():
            for axis, expr in enumerate((self.x, self.y, self.z)):
                out.force[active, axis] += expr.value(time[active])


@dataclass(frozen=True)
class RandomForceDisturbance:
    """Gaussian gusts: a world-frame force redrawn every ``hold`` seconds within ``(start, end]``.

    Each held value comes from a generator keyed by this entry's seed (derived from the
    scenario seed) and the slot number, so a run is reproducible bit for bit.

    Attributes:
      start, end: the active window, s.
      sigma: standard deviation per world axis, N, shape (3,).
      hold: how long each draw is held, s.
      seed: seed of this entry's draws (derived from the scenario seed).
    """

    start: float
    end: float
    sigma: tuple[float, float, float]
    hold: float
    seed: int

    def sample(self, time: np.ndarray, out: DisturbanceSamples) -> None:
        """Add the held Gaussian force inside the window into ``out``."""
        active = _window(time, self.start, self.end)
        if not active.any():
            return
        slot = np.floor((time[active] - self.start) / self.hold).astype(np.int64)
        # One generator per slot, keyed by (seed, slot): a chunk needs only its own slots,
        # and the draws do not depend on how the run is chunked.
        slots, inverse = np.unique(slot, return_inverse=True)
        draws = np.array([np.random.default_rng([self.seed, int(k)]).standard_normal(3) for k in slots])
        out.force[active] += draws[inverse] * np.asarray(self.sigma)


def sample_disturbances(disturbances: Sequence[Disturbance], time: np.ndarray) -> DisturbanceSamples:
    """Sum every disturbance on a time grid.

    Args:
      disturbances: the scenario's entries.
      time: sample times, s, shape (n,).
    """
    out = DisturbanceSamples.zeros(len(time))
    for disturbance in disturbances:
        disturbance.sample(time, out)
    return out


class DisturbanceBatch:
    """Every vehicle's disturbances, sampled together on each chunk's time grid.

    The same sums as :func:`sample_disturbances` per vehicle. A campaign mostly varies a number in
    an otherwise shared scenario, so vehicles whose entries differ only in constant components are
    sampled together: their expressions of t once, their constants as a column. The groups are
    found once, when the batch is made.

    Args:
      entries: each vehicle's disturbances.
    """

    def __init__(self, entries: Sequence[Sequence[Disturbance]]) -> None:
        self.entries = [tuple(e) for e in entries]
        groups: dict[tuple, list[int]] = {}
        for i, vehicle in enumerate(self.entries):
            if vehicle:
                groups.setdefault(tuple(_structure(d) for d in vehicle), []).append(i)
        self._groups = [(key, members, _as_slice(members)) for key, members in groups.items()]
        # Each group's constant components as columns over its members, drawn once.
        self._constants = {
            (g, k, name): np.array([getattr(self.entries[i][k], name).constant for i in members])
            for g, (_, members, _) in enumerate(self._groups)
            for k, entry in enumerate(self.entries[members[0]])
            for name in getattr(entry, "components", ())
            if getattr(entry, name).constant is not None
        }

    def sample_into(self, time: np.ndarray, angular: np.ndarray, force: np.ndarray) -> None:
        """Write the angular accelerations and forces at ``time`` (s, shape (T,)) into the zeroed
        ``angular`` and ``force`` (rad/s² and N, shapes (T, N, 3))."""
        for g, (key, members, columns) in enumerate(self._groups):
            if any(k[0] == "sampled" for k in key):  # e.g. seeded gusts: each vehicle its own draws
                for i in members:
                    samples = sample_disturbances(self.entries[i], time)
                    angular[:, i], force[:, i] = samples.angular_acceleration, samples.force
                continue
            for k, entry in enumerate(self.entries[members[0]]):
                active = np.nonzero(_window(time, entry.start, entry.end))[0]
                if not len(active):
                    continue
                ticks = slice(active[0], active[-1] + 1)  # a window is a span of time
                out = angular if entry.target == "angular_acceleration" else force
                for axis, name in enumerate(entry.components):
                    expr = getattr(entry, name)
                    if expr.constant is not None:
                        out[ticks, columns, axis] += self._constants[g, k, name][None, :]
                    else:
                        out[ticks, columns, axis] += expr.value(time[ticks])[:, None]


def _as_slice(members: list[int]) -> slice | list[int]:
    # Consecutive vehicles as a slice: a view to add into, not a gather and a scatter.
    if members == list(range(members[0], members[-1] + 1)):
        return slice(members[0], members[-1] + 1)
    return members


def _structure(entry: Disturbance) -> tuple:
    # What must be equal for vehicles to share the sampling: kind, window, and the non-constant expressions.
    components = getattr(entry, "components", None)
    if components is None:
        return ("sampled", id(entry))
    exprs = tuple(None if getattr(entry, c).constant is not None else getattr(entry, c).text for c in components)
    return (type(entry).__name__, entry.start, entry.end, exprs)
