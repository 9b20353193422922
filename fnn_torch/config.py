"""Structured-config schemas for the Hydra entry points, derived from the library's own dataclasses.

The library's parameter dataclasses are frozen (pure step functions over frozen params); OmegaConf makes
frozen dataclasses read-only, so the schemas here are unfrozen copies with the same fields, types and
defaults: one source of truth, and a typo or a wrong type in a YAML file or an override fails at compose
time, before any work starts.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from typing import Any

from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams


def schema_of(cls: type) -> type:
    """An unfrozen dataclass with the fields, resolved types and defaults of the dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    fields = [(f.name, hints[f.name], field(default=f.default)) for f in dataclasses.fields(cls)]
    return dataclasses.make_dataclass(f"{cls.__name__}Schema", fields)


VehicleSchema = schema_of(VehicleParams)
SonarSchema = schema_of(SonarConfig)


@dataclass
class ScenarioSchema:
    name: str = "paper"  # a builder of fnn_torch.sim.scenarios.make_scenarios
    params: dict[str, Any] = field(default_factory=dict)  # the builder's keyword arguments
    disturbance: dict[str, Any] | None = None  # fields of scenarios.Disturbance, applied to every scenario


@dataclass
class TrainSchema:
    seed: int = 0
    vehicle: VehicleSchema = field(default_factory=VehicleSchema)  # type: ignore[valid-type]
    sonar: SonarSchema = field(default_factory=SonarSchema)  # type: ignore[valid-type]
    scenario: ScenarioSchema = field(default_factory=ScenarioSchema)
    plots: bool = True  # write figures (needs matplotlib)


def register() -> None:
    """Register the schemas in Hydra's ConfigStore (``configs/train.yaml`` lists ``train_schema`` first)."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="train_schema", node=TrainSchema)


def build(cfg) -> tuple[VehicleParams, SonarConfig, list]:
    """Library objects from a composed config: vehicle params, sonar config, scenarios."""
    from omegaconf import OmegaConf

    from fnn_torch.sim.scenarios import make_scenarios

    vehicle = VehicleParams(**OmegaConf.to_container(cfg.vehicle, resolve=True))
    sonar = SonarConfig(**OmegaConf.to_container(cfg.sonar, resolve=True))
    sc = OmegaConf.to_container(cfg.scenario, resolve=True)
    scenarios = make_scenarios(sc["name"], disturbance=sc.get("disturbance"), **sc.get("params", {}))
    return vehicle, sonar, scenarios
