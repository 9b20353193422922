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

from fnn_torch import checks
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
class AUVAvoidSettings:
    """The checked settings of an environment (the module's table); ``settings`` makes them from what was given."""

    families: tuple[str, ...] | None  # fresh worlds of these families, or
    pool: tuple[Scenario, ...] | None  # these scenarios in turn
    faults: dict | None  # ``faults.disturbance``'s levels on every flight; None: each scenario's own
    lagged: float | np.ndarray  # the chance that a flight lags a period, or one flag per scenario of ``pool``
    vehicle: VehicleParams
    sonar: SonarConfig
    limits: bool
    objective: object  # with ``Objective``'s weights

    def __post_init__(self) -> None:
        checks.boolean(self, "limits")
        if isinstance(self.lagged, np.ndarray):
            if self.lagged.dtype != bool or self.pool is None or self.lagged.shape != (len(self.pool),):
                raise ValueError(f"AUVAvoidSettings.lagged as a list must hold one flag (True or False) per "
                                 f"scenario, got {self.lagged.tolist()} for "
                                 f"{'families' if self.pool is None else f'{len(self.pool)} scenarios'}")
        else:
            checks.probability(self, "lagged")
        for name, kind in (("vehicle", VehicleParams), ("sonar", SonarConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"AUVAvoidSettings.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")
        missing = [w for w in WEIGHTS if not hasattr(self.objective, w)]
        if missing:
            raise ValueError(f"AUVAvoidSettings.objective must have the Objective's weights; {self.objective!r} "
                             f"lacks {missing}")


WEIGHTS = ("goal", "collision", "time", "clearance", "margin_m", "effort", "progress")


def settings(given: dict, base: AUVAvoidSettings | None = None) -> AUVAvoidSettings:
    """``given`` (constructor keywords or reset options) over ``base``: names made into what they name
    (families, a scenario set, "combined", a vehicle's dynamics), then each field checked; a bad one is a
    ValueError that names it."""
    unknown = sorted(set(given) - set(SETTINGS))
    if unknown:
        raise ValueError(f"AUVAvoid: unknown option(s) {unknown}; the options are {list(SETTINGS)}")
    if "families" in given and "scenarios" in given:
        raise ValueError("AUVAvoid: give families or scenarios, not both")
    if base is None:
        from fnn_torch.gym.reward import default_objective

        base = AUVAvoidSettings(TRAINED, None, None, 0.0, VehicleParams(), SonarConfig(), False,
                                given.get("objective") or default_objective())
    made = {"families": lambda v: {"families": _families(v), "pool": None},
            "scenarios": lambda v: {"pool": _pool(v), "families": None},
            "faults": lambda v: {"faults": _faults(v)},
            "lagged": lambda v: {"lagged": np.asarray(v) if isinstance(v, list | tuple | np.ndarray) else v},
            "vehicle": lambda v: {"vehicle": _vehicle(v)}}
    changes = {}
    for key, value in given.items():
        if value is None and key != "faults":
            continue  # not given
        changes |= made[key](value) if key in made else {key: value}
    return dataclasses.replace(base, **changes)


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
    """The levels of ``faults`` (None, "combined" or a dict of them), checked by the ``Disturbance`` they make."""
    from fnn_torch.faults import COMBINED, disturbance
    from fnn_torch.sim.scenarios import open_water

    if faults is None:
        return None
    if faults == "combined":
        return dict(COMBINED)
    if not isinstance(faults, dict):
        raise ValueError(f"AUVAvoid: faults must be None, 'combined' or a dict of {FAULT_LEVELS}, got {faults!r}")
    unknown = sorted(set(faults) - set(FAULT_LEVELS))
    if unknown:
        raise ValueError(f"AUVAvoid: unknown fault levels {unknown}; the levels are {list(FAULT_LEVELS)}")
    try:
        disturbance(open_water(), **faults)  # the Disturbance's own checks, in its wording
    except TypeError:
        raise ValueError(f"AUVAvoid: fault levels must be numbers, got {faults!r}") from None
    return dict(faults)


def _vehicle(vehicle) -> VehicleParams:
    if isinstance(vehicle, VehicleParams):
        return vehicle
    if vehicle not in DYNAMICS:
        raise ValueError(f"AUVAvoid: vehicle must be one of {DYNAMICS} or a VehicleParams, got {vehicle!r}")
    return VehicleParams(dynamics=vehicle)


class Draws:
    """The scenarios (with their faults) and the lag flags of the flights, in the order they begin."""

    def __init__(self, s: AUVAvoidSettings, rng: np.random.Generator) -> None:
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
