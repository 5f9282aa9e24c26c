"""Flight controllers: discrete-time laws on typed state and reference, free of mujoco and rerun.

The registry maps a name to a gains dataclass, its defaults and a constructor;
:func:`make_controller` is the one place that turns a name and gain overrides into
a controller.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from controllers.base import Controller, ControllerFactory, ControllerOutput, gains_from_mapping
from controllers.eso_dsmc import EsoDsmcController, EsoDsmcGains
from controllers.pd import PdController, PdGains
from controllers.se3 import Se3Controller, Se3Gains
from quadsim.errors import ConfigError
from quadsim.types import VehicleParams

__all__ = [
    "REGISTRY",
    "Controller",
    "ControllerOutput",
    "ControllerSpec",
    "EsoDsmcController",
    "EsoDsmcGains",
    "PdController",
    "PdGains",
    "Se3Controller",
    "Se3Gains",
    "make_controller",
    "resolve_gains",
]


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller.

    Attributes:
      name: registry name, as scenarios and the CLI spell it.
      summary: one line for ``quadsim list``.
      factory: builds the controller from gains, nominal parameters and period.
      default_gains: the gains a scenario's overrides start from.
    """

    name: str
    summary: str
    factory: ControllerFactory
    default_gains: Any


REGISTRY: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "eso-dsmc",
            "the paper: disturbance observer + dual-power SMC (attitude), exponential-reaching SMC (position)",
            EsoDsmcController,
            EsoDsmcGains(),
        ),
        ControllerSpec(
            "dsmc",
            "the same sliding-mode controller with the observer off",
            EsoDsmcController,
            EsoDsmcGains(observer=False),
        ),
        ControllerSpec("pd", "cascaded PD baseline (position PD, attitude PD), no observer", PdController, PdGains()),
        ControllerSpec(
            "se3", "geometric tracking control on SE(3) (Lee, Leok, McClamroch 2010)", Se3Controller, Se3Gains()
        ),
    )
}


def resolve_gains(name: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """Validate a controller name and gain overrides into its gains dataclass.

    Raises:
      ConfigError: unknown controller (the message lists the registered ones) or a bad gain.
    """
    spec = REGISTRY.get(name)
    if spec is None:
        raise ConfigError(f"unknown controller {name!r}; registered controllers: {', '.join(REGISTRY)}")
    return gains_from_mapping(type(spec.default_gains), overrides or {}, base=spec.default_gains)


def make_controller(name: str, gains: Any, params: VehicleParams, dt: float) -> Controller:
    """Build a registered controller.

    Args:
      name: registry name.
      gains: its gains dataclass (from :func:`resolve_gains`) or a mapping of overrides.
      params: nominal vehicle model.
      dt: control period, s.
    """
    if isinstance(gains, Mapping) or gains is None:
        gains = resolve_gains(name, gains)
    return REGISTRY[name].factory(gains, params, dt)
