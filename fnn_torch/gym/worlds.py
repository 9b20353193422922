"""What the environments fly: the settings of ``reset(options=...)`` and the constructor, checked once, and the
scenario each new flight takes.

==============  ==============================================================================================
setting         meaning
==============  ==============================================================================================
``families``    world family names (``sim.families``): every flight a fresh world of one of them, drawn from
                the environment's seed (default: the closed-loop stage's families, ``TRAINED``)
``scenarios``   instead: a scenario set's name (``sim.scenarios.SCENARIOS``: "suite", "traps", ...) or a list
                of ``Scenario``; the flights take them in order, again from the first after the last
``faults``      None: each scenario's own disturbance (a family's worlds are calm); "combined": the fault
                sweep's combination (1 m sonar noise, 10 % dropouts, 0.3 m/s across the track); or a dict of
                ``faults.disturbance``'s levels (``noise_std_m``, ``dropout_prob``, ``spurious_prob``,
                ``current_mps``, ``velocity_noise_mps``, ``bottom_lock_loss_prob``), on every flight
``lagged``      the chance that a flight flies one period late (the command of the period before; the
                training's latency fault), or with ``scenarios`` a list of one flag per scenario
``vehicle``     "kinematic" (the rate-limited point), "remus100" (the 6-DOF REMUS 100) or a ``VehicleParams``
``sonar``       a ``SonarConfig`` (default ``SonarConfig()``: D = 50 m)
``limits``      True: the action passes the contract's command limits before it flies (the altitude floor and
                the stop envelope, as a controller file applies them); default False
``objective``   the closed-loop ``Objective`` whose per-step terms are the reward (default ``Objective()``)
==============  ==============================================================================================
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fnn_torch.sim.families import FAMILIES, draw
from fnn_torch.sim.scenarios import SCENARIOS, Scenario, make_scenarios
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.typical import KINDS
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.spec import DYNAMICS

#: the families python train.py's closed-loop stage trains on (configs/closed_loop/cmaes.yaml: every typical kind,
#: clutter, passages and climbs; traps and the others at 0 worlds a generation)
TRAINED = (*KINDS, "clutter", "passage", "climb")
#: the time limit of a fresh world of a family other than the typical kinds (whose worlds give 160 s): the stage's
#: (closed_loop.episode_time_s + 40 s)
FAMILY_TIME_S = 200.0
SETTINGS = ("families", "scenarios", "faults", "lagged", "vehicle", "sonar", "limits", "objective")
FAULT_LEVELS = ("noise_std_m", "dropout_prob", "spurious_prob", "current_mps", "velocity_noise_mps",
                "bottom_lock_loss_prob")


@dataclass(frozen=True)
class Settings:
    """The checked settings of an environment (the module's table)."""

    families: tuple[str, ...] | None
    pool: tuple[Scenario, ...] | None
    faults: dict | None
    lagged: float | np.ndarray
    vehicle: VehicleParams
    sonar: SonarConfig
    limits: bool
    objective: object


def settings(given: dict, base: Settings | None = None) -> Settings:
    """``given`` (constructor keywords or reset options) over ``base``, each checked; a bad one is a ValueError
    that names it."""
    unknown = sorted(set(given) - set(SETTINGS))
    if unknown:
        raise ValueError(f"AUVAvoid: unknown option(s) {unknown}; the options are {list(SETTINGS)}")
    if base is None:
        from fnn_torch.gym.reward import default_objective

        base = Settings(TRAINED, None, None, 0.0, VehicleParams(), SonarConfig(), False, None)
        if given.get("objective") is None:
            given = {**given, "objective": default_objective()}
    changes = {k: v for k, v in given.items() if v is not None or k in ("faults",)}
    if "families" in changes and "scenarios" in changes:
        raise ValueError("AUVAvoid: give families or scenarios, not both")
    out = dataclasses.replace(base)
    if "families" in changes:
        out = dataclasses.replace(out, families=_families(changes["families"]), pool=None)
    if "scenarios" in changes:
        out = dataclasses.replace(out, pool=_pool(changes["scenarios"]), families=None)
    if "faults" in changes:
        out = dataclasses.replace(out, faults=_faults(changes["faults"]))
    if "lagged" in changes:
        out = dataclasses.replace(out, lagged=_lagged(changes["lagged"]))
    if "vehicle" in changes:
        out = dataclasses.replace(out, vehicle=_vehicle(changes["vehicle"]))
    if "sonar" in changes:
        if not isinstance(changes["sonar"], SonarConfig):
            raise ValueError(f"AUVAvoid: sonar must be a SonarConfig, got {changes['sonar']!r}")
        out = dataclasses.replace(out, sonar=changes["sonar"])
    if "limits" in changes:
        if not isinstance(changes["limits"], bool):
            raise ValueError(f"AUVAvoid: limits must be True or False, got {changes['limits']!r}")
        out = dataclasses.replace(out, limits=changes["limits"])
    if "objective" in changes:
        out = dataclasses.replace(out, objective=_objective(changes["objective"]))
    if isinstance(out.lagged, np.ndarray) and (out.pool is None or len(out.lagged) != len(out.pool)):
        raise ValueError("AUVAvoid: lagged as a list needs scenarios of the same length (one flag per scenario), "
                         f"got {len(out.lagged)} flags for {'families' if out.pool is None else len(out.pool)}")
    return out


def _families(names) -> tuple[str, ...]:
    names = (names,) if isinstance(names, str) else tuple(names)
    unknown = [n for n in names if n not in FAMILIES]
    if not names or unknown:
        raise ValueError(f"AUVAvoid: unknown world families {unknown or names!r}; the families are {sorted(FAMILIES)}")
    return names


def _pool(scenarios) -> tuple[Scenario, ...]:
    if isinstance(scenarios, str):
        if scenarios not in SCENARIOS:
            raise ValueError(f"AUVAvoid: unknown scenario set {scenarios!r}; the sets are {sorted(SCENARIOS)}")
        return tuple(make_scenarios(scenarios))
    pool = tuple(scenarios) if isinstance(scenarios, Sequence) else ()
    if not pool or not all(isinstance(s, Scenario) for s in pool):
        raise ValueError("AUVAvoid: scenarios must be a scenario set's name or a non-empty list of Scenario, got "
                         f"{type(scenarios).__name__}")
    return pool


def _faults(faults) -> dict | None:
    from fnn_torch.faults import COMBINED

    if faults is None:
        return None
    if faults == "combined":
        return dict(COMBINED)
    if not isinstance(faults, dict):
        raise ValueError(f"AUVAvoid: faults must be None, 'combined' or a dict of {FAULT_LEVELS}, got {faults!r}")
    unknown = sorted(set(faults) - set(FAULT_LEVELS))
    if unknown:
        raise ValueError(f"AUVAvoid: unknown fault levels {unknown}; the levels are {list(FAULT_LEVELS)}")
    bad = {k: v for k, v in faults.items() if isinstance(v, bool) or not isinstance(v, int | float)
           or not np.isfinite(v) or (k != "current_mps" and v < 0)}
    if bad:
        raise ValueError(f"AUVAvoid: fault levels must be finite numbers (>= 0 but the current), got {bad}")
    return dict(faults)


def _lagged(lagged) -> float | np.ndarray:
    if isinstance(lagged, int | float) and not isinstance(lagged, bool):
        if not 0.0 <= lagged <= 1.0:
            raise ValueError(f"AUVAvoid: lagged as a chance must be in [0, 1], got {lagged!r}")
        return float(lagged)
    flags = np.asarray(lagged)
    if flags.ndim != 1 or flags.dtype != bool:
        raise ValueError(f"AUVAvoid: lagged must be a chance in [0, 1] or a list of booleans, got {lagged!r}")
    return flags


def _vehicle(vehicle) -> VehicleParams:
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if vehicle not in DYNAMICS:
        raise ValueError(f"AUVAvoid: vehicle must be one of {DYNAMICS} or a VehicleParams, got {vehicle!r}")
    return VehicleParams(dynamics=vehicle)


def _objective(objective):
    weights = ("goal", "collision", "time", "clearance", "margin_m", "effort", "progress")
    missing = [w for w in weights if not hasattr(objective, w)]
    if missing:
        raise ValueError(f"AUVAvoid: objective must have the Objective's weights; {objective!r} lacks {missing}")
    return objective


class Draws:
    """The scenarios (with their faults) and the lag flags of the flights, in the order they begin."""

    def __init__(self, s: Settings, rng: np.random.Generator) -> None:
        self.s, self.rng, self.next = s, rng, 0

    def take(self, n: int) -> tuple[list[Scenario], np.ndarray]:
        """The next ``n`` flights: their scenarios and whether each lags a period."""
        s = self.s
        if s.pool is not None:
            k = (self.next + np.arange(n)) % len(s.pool)
            self.next += n
            scenarios = [s.pool[i] for i in k]
            lagged = s.lagged[k] if isinstance(s.lagged, np.ndarray) else self.rng.random(n) < s.lagged
        else:
            names = self.rng.choice(s.families, size=n)
            seeds = self.rng.integers(0, 2**31 - 1, size=n)
            scenarios = [draw(str(name), int(seed), 1)[0] for name, seed in zip(names, seeds, strict=True)]
            scenarios = [sc if sc.family in KINDS else dataclasses.replace(sc, max_time_s=FAMILY_TIME_S)
                         for sc in scenarios]
            lagged = self.rng.random(n) < s.lagged
        if s.faults is not None:
            from fnn_torch.faults import disturbance

            scenarios = [dataclasses.replace(sc, disturbance=disturbance(sc, **s.faults)) for sc in scenarios]
        return scenarios, np.asarray(lagged, dtype=bool)
