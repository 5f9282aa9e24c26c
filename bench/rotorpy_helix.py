"""RotorPy 3 on the paper's helix at 1 kHz: µs per simulated step (a benchmark-only dependency).

Run on its own (``python bench/rotorpy_helix.py SECONDS``) or from ``bench/bench.py``; prints JSON.
RotorPy flies its own vehicle (Crazyflie parameters) with its SE(3) controller; what is compared
is the cost of one simulated step of a closed loop at the same rate on the same trajectory.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np


class Helix:
    """x = cos t, y = sin t, z = t + 2, yaw π/3, with the derivatives RotorPy's flat outputs need."""

    def update(self, t: float) -> dict:
        c, s = np.cos(t), np.sin(t)
        zero = np.zeros(3)
        return {
            "x": np.array([c, s, t + 2.0]), "x_dot": np.array([-s, c, 1.0]), "x_ddot": np.array([-c, -s, 0.0]),
            "x_dddot": np.array([s, -c, 0.0]), "x_ddddot": np.array([c, s, 0.0]) + zero,
            "yaw": np.pi / 3, "yaw_dot": 0.0, "yaw_ddot": 0.0,
        }  # fmt: skip


def main(seconds: float = 2.0) -> dict:
    """Time RotorPy's Environment on the helix for ``seconds`` of simulated time at 1 kHz."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    initial = {"x": np.array([2.0, 1.0, 0.0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
               "wind": np.zeros(3), "rotor_speeds": np.ones(4) * 1788.53}  # fmt: skip
    vehicle = Multirotor(quad_params, initial_state=initial)
    environment = Environment(vehicle=vehicle, controller=SE3Control(quad_params), trajectory=Helix(), sim_rate=1000)
    start = time.perf_counter()
    result = environment.run(t_final=seconds, terminate=False, plot=False, animate_bool=False, verbose=False)
    wall = time.perf_counter() - start
    steps = len(result["time"])
    import rotorpy

    final_error = float(np.linalg.norm(result["state"]["x"][-1] - Helix().update(seconds)["x"]))
    return {"rotorpy_version": getattr(rotorpy, "__version__", "3"), "simulated_s": seconds, "steps": steps,
            "us_per_step": wall / steps * 1e6, "final_position_error_m": final_error}  # fmt: skip


if __name__ == "__main__":
    print(json.dumps(main(float(sys.argv[1]) if len(sys.argv) > 1 else 2.0)))
