"""The closed loop: determinism, zero-order hold, rates, divergence reported with its record kept."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import make_controller
from quadsim.app.runs import engine_inputs, run_scenario
from quadsim.config.scenario import load_scenario
from quadsim.errors import ConfigError
from quadsim.sim.clock import substeps
from quadsim.sim.engine import simulate
from quadsim.sim.metrics import compute_metrics
from quadsim.sim.results import SimResult, Status


def test_same_scenario_and_seed_give_bit_identical_runs():
    scenario = load_scenario("gusts", ["duration=2"])  # has a seeded random disturbance
    first, second = run_scenario(scenario, "eso-dsmc").result, run_scenario(scenario, "eso-dsmc").result
    for name in ("position", "quaternion", "thrust", "moment", "d_hat", "disturbance_force"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    other = run_scenario(load_scenario("gusts", ["duration=2", "seed=8"]), "eso-dsmc").result
    assert not np.array_equal(first.disturbance_force, other.disturbance_force)


def test_substeps_must_be_whole():
    assert substeps(0.004, 0.001) == 4
    assert substeps(0.003, 0.001) == 3  # 0.003/0.001 = 2.9999999999999996 in floating point
    with pytest.raises(ConfigError, match="not a whole multiple"):
        substeps(0.0025, 0.001)


def test_command_is_held_between_control_ticks():
    scenario = load_scenario("hover", ["duration=0.2", "control_period=0.005"])
    result = run_scenario(scenario, "eso-dsmc").result
    assert len(result.time) == 40
    assert result.time[1] == pytest.approx(0.005)


def test_slower_control_still_tracks_the_paper_helix():
    fast = run_scenario(load_scenario("paper_table2"), "eso-dsmc").metrics.position_rmse
    slow = run_scenario(load_scenario("paper_table2", ["control_period=0.002"]), "eso-dsmc").metrics.position_rmse
    assert slow < 3 * fast


def test_divergence_is_reported_with_the_record_so_far():
    # An attitude loop this weak cannot hold 8 rad/s² of disturbance: the vehicle tips over.
    scenario = load_scenario("paper_table2", ["controllers.pd.attitude_kp=4", "controllers.pd.attitude_kd=1"])
    outcome = run_scenario(scenario, "pd")
    result = outcome.result
    assert result.status is Status.DIVERGED
    assert "tilt exceeded 85°" in result.reason or "position error exceeded" in result.reason
    assert 2.0 < result.end_time < 12.0
    assert len(result.time) == round(result.end_time / result.control_period)
    assert len(result.position) == len(result.time) == len(result.reference_position)
    assert outcome.metrics.settling_time is None
    assert not outcome.ok


class _BreaksAt:
    """A controller that returns a NaN thrust from ``t_break`` on."""

    dt = 0.001

    def __init__(self, inner, t_break: float):
        self.inner, self.t_break = inner, t_break

    def reset(self):
        self.inner.reset()

    def update(self, t, state, ref):
        out = self.inner.update(t, state, ref)
        return out._replace(thrust=float("nan")) if t >= self.t_break else out


def test_non_finite_command_ends_the_run_on_its_tick():
    config, run = engine_inputs(load_scenario("hover", ["duration=1"]))
    law = _BreaksAt(make_controller("pd", {}, run.nominal.params, 0.001), 0.5)
    (outcome,) = simulate(config, [run], law, names=("hover", "pd"))
    result = outcome.result
    assert result.status is Status.FAILED  # a broken controller, not a diverging flight
    assert result.reason == "controller 'pd' returned a command that is not finite at tick 500 (t = 0.500 s)"
    assert result.end_time == pytest.approx(0.5)
    assert len(result.time) == 500  # ticks 0..499; tick 500's command broke the limit
    assert np.isfinite(result.position).all()


def test_the_record_ends_at_the_first_tick_past_a_limit_even_late_in_a_chunk():
    """A weak attitude loop tips over: the record stops where the tilt first exceeds 85°, not at a chunk end."""
    scenario = load_scenario("paper_table2", ["controllers.pd.attitude_kp=4", "controllers.pd.attitude_kd=1"])
    result = run_scenario(scenario, "pd").result
    tilt = np.degrees(np.arccos(1 - 2 * (result.quaternion[:, 1] ** 2 + result.quaternion[:, 2] ** 2)))
    assert tilt.max() <= 85.0
    assert "tilt exceeded 85°" in result.reason
    assert len(result.time) % 1024 != 0


def test_result_round_trips_through_npz(tmp_path):
    result = run_scenario(load_scenario("hover", ["duration=0.3"]), "pd").result
    result.save(tmp_path / "r.npz")
    loaded = SimResult.load(tmp_path / "r.npz")
    assert loaded.status is result.status and loaded.controller == "pd" and loaded.reason is None
    np.testing.assert_array_equal(loaded.position, result.position)
    np.testing.assert_array_equal(loaded.d_hat, result.d_hat)


@pytest.mark.parametrize("force", ["1e12", "1e300"])
def test_a_mujoco_warning_ends_the_record_at_its_tick_and_says_so_in_words(force):
    """A force beyond what MuJoCo can integrate from t = 1 s: the physics step of tick 1001 warns (huge QACC).

    The record keeps ticks 0 … 1001 whole (every state finite) and ends at 1.002 s, the first state the warned
    step spoiled; the reason is MuJoCo's, in words, not the limit that the spoiled state breaks next (a command
    beyond 10⁶ N, or a command that is not finite, which would blame the controller) and not MuJoCo's own clock.
    """
    push = f"disturbance=[{{kind='force', start=1.0, end=2.0, z='{force}'}}]"
    scenario = load_scenario("hover", ["duration=3", push])
    outcome = run_scenario(scenario, "pd")
    result = outcome.result
    assert result.status is Status.DIVERGED
    assert result.reason == ("MuJoCo found the simulation unstable: a NaN, infinite or huge (beyond 1e10) z "
                             "acceleration at t = 1.002 s")  # fmt: skip
    assert len(result.time) == 1002 and result.time[-1] == pytest.approx(1.001) and result.end_time == 1.002
    assert np.isfinite(result.position).all() and np.isfinite(result.thrust).all()
    # The metrics are those of the record kept (the spoiled tick after it, infinite, does not make them NaN).
    assert outcome.metrics == compute_metrics(result, scenario.metrics.transient, scenario.metrics.settle_band)
    assert outcome.metrics.thrust_effort is not None and outcome.metrics.rotor_energy is not None


def test_mujoco_warnings_in_words():
    from quadsim.sim.engine import mujoco_warning_reason

    words = {
        "Nan, Inf or huge value in QPOS at DOF 4. The simulation is unstable. Time = 0.5000.": "attitude quaternion",
        "Nan, Inf or huge value in QVEL at DOF 1. The simulation is unstable. Time = 1.0010.": "a NaN, infinite or "
        "huge (beyond 1e10) y velocity",
        "Nan, Inf or huge value in QACC at DOF 5. The simulation is unstable. Time = 2.0000.": "angular acceleration "
        "about body z",
    }
    for message, expected in words.items():
        reason = mujoco_warning_reason(message)
        assert expected in reason and "Time" not in reason, reason
    assert mujoco_warning_reason("Pre-allocated constraint buffer is full. Time = 0.1000.") == \
        "MuJoCo warned: Pre-allocated constraint buffer is full"  # fmt: skip
