"""The batched disturbance sampling and the batched chattering index equal their one-vehicle forms."""

from __future__ import annotations

import numpy as np

from quadsim.sim.metrics import power_share_above, power_shares_above
from quadsim.world.disturbances import (
    AttitudeDisturbance,
    DisturbanceBatch,
    ForceDisturbance,
    RandomForceDisturbance,
    sample_disturbances,
)
from quadsim.world.expressions import parse_expression as e


def test_a_batch_of_vehicles_samples_what_each_vehicle_samples_alone():
    # Vehicles 0, 2 and 4 share the structure (their constants differ), so they are sampled as one
    # group that is not a range of vehicles; 1 has an expression of t where the others have a
    # constant; 3 has seeded gusts; 5 has nothing.
    def attitude(roll: str) -> AttitudeDisturbance:
        return AttitudeDisturbance(1.0, 3.0, e(roll), e("-8 - 2.4*sin(pi*t/4)"), e("6"))

    push = ForceDisturbance(0.5, 2.5, e("2"), e("0"), e("cos(t)"))
    entries = [
        (attitude("-8"), push),
        (attitude("sin(3*t)"),),
        (attitude("4"), push),
        (RandomForceDisturbance(0.0, 4.0, (1.0, 2.0, 0.5), 0.1, seed=7), attitude("1")),
        (attitude("-12.5"), push),
        (),
    ]
    time = np.arange(0, 4000) * 1e-3
    world = np.zeros((len(time), len(entries), 9))
    DisturbanceBatch(entries).sample_into(time, world[:, :, 0:3], world[:, :, 3:6])
    for i, vehicle in enumerate(entries):
        alone = sample_disturbances(vehicle, time)
        np.testing.assert_array_equal(world[:, i, 0:3], alone.angular_acceleration, err_msg=f"vehicle {i}")
        np.testing.assert_array_equal(world[:, i, 3:6], alone.force, err_msg=f"vehicle {i}")
    assert np.abs(world[:, 3, 3:6]).max() > 0.1  # the gusts are there


def test_the_batched_chattering_index_equals_a_direct_spectrum():
    # 10 Hz cut on a 1 kHz signal: a 3 Hz tone below it, a 40 Hz tone of a third the amplitude above.
    rng = np.random.default_rng(3)
    t = np.arange(3000) * 1e-3

    def tones(a: float) -> np.ndarray:
        return np.sin(2 * np.pi * 3 * t) + a * np.sin(2 * np.pi * 40 * t) + 0.5 + 0.01 * rng.standard_normal(len(t))

    signals = np.stack([np.stack([tones(a) for a in (0.0, 1 / 3, 1.0)]) for _ in range(20)])  # (20, 3 columns, n)
    shares = power_shares_above(signals, 1e-3, 10.0)
    for k in range(len(signals)):
        spectrum = np.abs(np.fft.rfft(signals[k] - signals[k].mean(axis=1, keepdims=True), axis=1)) ** 2
        frequency = np.fft.rfftfreq(len(t), 1e-3)
        direct = spectrum[:, frequency > 10.0].sum() / spectrum.sum()
        assert abs(shares[k] - direct) < 1e-12
        assert abs(power_share_above(signals[k].T, 1e-3, 10.0) - direct) < 1e-12
    # The columns' powers add: above the cut 0 + 1/9 + 1 of 1 + 10/9 + 2 in all (tone powers ∝ amplitude²).
    assert abs(shares[0] - (1 / 9 + 1) / (1 + 10 / 9 + 2)) < 0.005
