"""quadsim: a MuJoCo testbed for quadcopter flight controllers.

The public API is imported lazily, so that ``quadsim --help`` and the
``controllers`` package (which imports ``quadsim.types``) stay free of mujoco.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "MujocoQuadPlant": "quadsim.plant",
    "simulate": "quadsim.simulate",
    "Limits": "quadsim.simulate",
    "SimResult": "quadsim.results",
    "Status": "quadsim.results",
    "Scenario": "quadsim.scenario",
    "load_scenario": "quadsim.scenario",
    "run_scenario": "quadsim.runs",
    "compute_metrics": "quadsim.metrics",
    "Metrics": "quadsim.metrics",
    "ExpressionReference": "quadsim.references",
    "parse_expression": "quadsim.expressions",
    "ConfigError": "quadsim.errors",
    "SimulationDiverged": "quadsim.errors",
    "AssetError": "quadsim.errors",
    "VehicleState": "quadsim.types",
    "VehicleParams": "quadsim.types",
    "ReferenceSample": "quadsim.types",
    "InitialCondition": "quadsim.types",
    "PlantOverrides": "quadsim.types",
    "VideoSettings": "quadsim.types",
    "IdealQuadPlant": "quadsim.ideal_plant",
    "simulate_batch": "quadsim.batch",
    "BatchSample": "quadsim.batch",
    "make_campaign": "quadsim.sweep",
    "run_campaign": "quadsim.sweep",
    "run_variants": "quadsim.compare",
    "write_recording": "quadsim.recording",
    "export_video": "quadsim.render",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'quadsim' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
