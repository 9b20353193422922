"""Flights of closed-loop training: fresh worlds with faults drawn per flight, the validation flights, and
whole populations of candidate controllers flown as one batched run with shared fault draws."""

from __future__ import annotations

import dataclasses
from concurrent.futures import Future

import numpy as np

from fnn_torch.background import run_here
from fnn_torch.data.typical import TypicalConfig, typical_scenarios
from fnn_torch.models.auv import AUVController
from fnn_torch.runtime import HeldController, SonarHold
from fnn_torch.sim.episode import EpisodeBatch, PassesAltitude, fault_levels, run_episodes
from fnn_torch.sim.families import FAMILIES, draw, random_climb, random_passage, random_trap
from fnn_torch.sim.scenarios import Disturbance, Scenario, clutter
from fnn_torch.sim.sonar import SonarConfig, apply_faults
from fnn_torch.sim.typical import KINDS
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.closed_loop.config import ClosedLoopConfig, FlightFaults
from fnn_torch.training.closed_loop.objective import Objective, flight_scores
from fnn_torch.training.closed_loop.vector import ParameterVector


def training_flights(cfg: ClosedLoopConfig, generation: int) -> tuple[list[Scenario], np.ndarray]:
    """Fresh worlds for one generation, each with its own fault draw; and which flights lag a period.

    ``worlds_per_kind`` typical worlds of every kind (``data.typical``), ``clutter_per_generation`` clutter
    fields (``scenarios.clutter`` with 6-14 obstacles), ``passages_per_generation`` passages
    (``random_passage``), ``traps_per_generation`` traps (``random_trap``), ``climbs_per_generation``
    tall vertical-plane obstacles (``random_climb``) and ``families``' counts of their families
    (``sim.families.draw``), less the families of ``hold_out``; all seeded by (cfg.seed, generation) in
    streams of their own: the clutter seeds start at 10^6, far from the suite's (0-7) and the validation set's
    (100-105).
    """
    seed = 1_000_003 * (cfg.seed + 1) + 7919 * generation
    held = set(cfg.hold_out)
    kinds = tuple(k for k in KINDS if k not in held)
    worlds = typical_scenarios(TypicalConfig(seed=seed, worlds_per_kind=cfg.worlds_per_kind, vehicles_per_world=1,
                                             episode_time_s=cfg.episode_time_s, kinds=kinds)) if kinds else []
    rng = np.random.default_rng(seed)
    longer = cfg.episode_time_s + 40.0
    for k in range(cfg.clutter_per_generation if "clutter" not in held else 0):
        field_seed = 1_000_000 * (cfg.seed + 1) + 100 * generation + k
        worlds.append(dataclasses.replace(clutter(field_seed, int(rng.integers(6, 15))), max_time_s=longer,
                                          family="clutter"))
    for name, build, count, stream in (("passage", random_passage, cfg.passages_per_generation, 29),
                                       ("trap", random_trap, cfg.traps_per_generation, 31),
                                       ("climb", random_climb, cfg.climbs_per_generation, 37)):
        own = np.random.default_rng((cfg.seed, generation, stream))  # its own stream: the others stay as they were
        worlds += [dataclasses.replace(build(own, k), max_time_s=longer, family=name)
                   for k in range(count if name not in held else 0)]
    for name, count in sorted(cfg.families.items()):
        if name not in held:
            worlds += [dataclasses.replace(w, max_time_s=longer) for w in draw(name, seed, count)]
    return with_drawn_faults(worlds, cfg.faults, rng)


def training_sonar(sonar: SonarConfig, faults: FlightFaults) -> SonarConfig:
    """``sonar`` with the noise rule that training's flights draw their faults by (``faults.noise_without_echo``)."""
    return dataclasses.replace(sonar, noise_without_echo=faults.noise_without_echo)


def with_drawn_faults(scenarios, faults: FlightFaults, rng) -> tuple[list[Scenario], np.ndarray]:
    """Each scenario with its own draw of ``faults`` (replacing its disturbance), and which ones lag a period."""
    f, out = faults, []
    for s in scenarios:
        on = rng.random(4) < f.prob
        level = rng.random(4)
        side = rng.choice([-1.0, 1.0])
        current = on[3] * level[3] * f.current_max_mps
        d = Disturbance(noise_std_m=on[0] * level[0] * f.noise_max_m, dropout_prob=on[1] * level[1] * f.dropout_max,
                        spurious_prob=on[2] * level[2] * f.spurious_max,
                        current_mps=(-current, 0.0, 0.0) if s.plane == "vertical" else (0.0, side * current, 0.0))
        out.append(dataclasses.replace(s, disturbance=d))
    return out, rng.random(len(out)) < f.latency_prob


def validation_flights(validation: list[Scenario], cfg: ClosedLoopConfig) -> tuple[list[Scenario], np.ndarray]:
    """What selection judges an estimate on, and which flights lag a period.

    ``validation`` as given (calm and its own disturbances) plus ``val_worlds_per_kind`` fresh worlds of
    every typical kind, of clutter and of each of ``validated_families`` (seeded apart from every training
    generation: worlds never trained on, vertical-plane ones included), less the worlds of the families of
    ``hold_out``, then all of them ``val_draws - 1`` more times with
    faults drawn per flight as in training. With ``val_repeats`` > 1 ``validation`` is flown that many times
    as it is (each flight draws its own sonar noise and dropouts).
    """
    held = set(cfg.hold_out)
    held_out = []
    if cfg.val_worlds_per_kind:
        seed = 900_000_011 + cfg.seed
        kinds = tuple(k for k in KINDS if k not in held)
        held_out = typical_scenarios(TypicalConfig(seed=seed, worlds_per_kind=cfg.val_worlds_per_kind,
                                                   vehicles_per_world=1, episode_time_s=cfg.episode_time_s,
                                                   kinds=kinds)) if kinds else []
        held_out = [dataclasses.replace(s, name=f"held-out {s.name}") for s in held_out]
        if "clutter" not in held:
            held_out += [dataclasses.replace(clutter(seed + k), name=f"held-out clutter {k}", family="clutter",
                                             max_time_s=cfg.episode_time_s + 40.0)
                         for k in range(cfg.val_worlds_per_kind)]
        for name in validated_families(cfg):
            held_out += [dataclasses.replace(w, name=f"held-out {w.name}", max_time_s=cfg.episode_time_s + 40.0)
                         for w in draw(name, seed, cfg.val_worlds_per_kind)]
    validation = [s for s in validation if s.family not in held]
    base = list(validation) + held_out
    flights = list(validation) * (cfg.val_repeats - 1) + base  # repeats: the same scenarios, other noise draws
    lagged = [np.zeros(len(flights), dtype=bool)]
    rng = np.random.default_rng((cfg.seed, 17))
    for _ in range(cfg.val_draws - 1):
        drawn, lag = with_drawn_faults(base, cfg.faults, rng)
        flights += drawn
        lagged.append(lag)
    return flights, np.concatenate(lagged)


def trained_families(cfg: ClosedLoopConfig) -> list[str]:
    """The world families whose fresh worlds the stage trains on, in the registry's order."""
    counts = {**dict.fromkeys(KINDS, cfg.worlds_per_kind), "clutter": cfg.clutter_per_generation,
              "passage": cfg.passages_per_generation, "trap": cfg.traps_per_generation,
              "climb": cfg.climbs_per_generation, **cfg.families}
    return [name for name in FAMILIES if counts.get(name) and name not in cfg.hold_out]


def validated_families(cfg: ClosedLoopConfig) -> list[str]:
    """The registry families (besides the typical kinds and clutter) whose fresh worlds validation flies: every
    one not held out with ``val_every_family``, else those ``families`` gives worlds."""
    return [name for name in FAMILIES if name not in KINDS and name != "clutter" and name not in cfg.hold_out
            and (cfg.val_every_family or cfg.families.get(name))]


class Lagged(PassesAltitude):
    """``controller`` with one control period of latency on the vehicles where ``lagged`` is True: they fly
    the previous command (course and speed held on the first period), as ``run_episodes(latency_steps=1)``."""

    def __init__(self, controller, lagged) -> None:
        self.controller, self.lagged = controller, np.asarray(lagged, dtype=bool)
        self.pending = None

    def reset(self, ctx=None) -> None:
        self.pending = None
        if hasattr(self.controller, "reset"):
            self.controller.reset(ctx)

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        command = np.asarray(self.controller(sonar, target_angle, speed, *altitude, **velocity), dtype=float)
        if self.pending is None:
            self.pending = np.column_stack([np.zeros((len(command), 2)), np.asarray(speed, float)[:, 0]])
        out = np.where(self.lagged[:, None], self.pending, command)
        self.pending = command
        return out


class CommonFaults(PassesAltitude):
    """Sonar faults applied before ``controller``, drawn once per flight and step and shared by every member
    of the population (common random numbers: candidates are ranked on the same draws, not on luck).

    ``noise_std_m``, ``dropout_prob``, ``spurious_prob`` (S,) per flight; the batch is P members x S flights.
    The fault model is ``sim.sonar.apply_faults``'s, fed by ``_SharedDraws``.
    """

    def __init__(self, controller, noise_std_m, dropout_prob, spurious_prob, members: int, sonar: SonarConfig,
                 seed: int) -> None:
        self.controller, self.members, self.sonar, self.seed = controller, members, sonar, seed
        self.levels = [np.tile(np.asarray(a, dtype=float), members) for a in (noise_std_m, dropout_prob,
                                                                               spurious_prob)]
        self.t = 0

    def reset(self, ctx=None) -> None:
        self.t = 0
        if hasattr(self.controller, "reset"):
            self.controller.reset(ctx)

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        draws = _SharedDraws(np.random.default_rng((self.seed, self.t)), self.members)
        self.t += 1
        out = apply_faults(sonar, self.sonar.range_m, draws, *self.levels, self.sonar.spurious_max_m,
                           self.sonar.noise_without_echo)
        return self.controller(out, target_angle, speed, *altitude, **velocity)


class _SharedDraws:
    """The generator methods ``apply_faults`` calls, each drawing for one member's flights (S, 5) and repeating
    the draw for every member."""

    def __init__(self, rng: np.random.Generator, members: int) -> None:
        self.rng, self.members = rng, members

    def _tiled(self, draw, shape) -> np.ndarray:
        return np.tile(draw((shape[0] // self.members, *shape[1:])), (self.members, 1))

    def standard_normal(self, shape) -> np.ndarray:
        return self._tiled(self.rng.standard_normal, shape)

    def random(self, shape) -> np.ndarray:
        return self._tiled(self.rng.random, shape)

    def uniform(self, low, high, shape) -> np.ndarray:
        return self._tiled(lambda sh: self.rng.uniform(low, high, sh), shape)


def fly(pv: ParameterVector, thetas, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
        hold_periods: int, objective: Objective, seed: int, lagged=None, recorder=None
        ) -> tuple[np.ndarray, EpisodeBatch]:
    """Every parameter vector (P, n) in every scenario (S), as one batched run: scores (P, S) and the batch.

    Each scenario's sonar faults are drawn by ``CommonFaults``, the same for every member; its current
    stays with the simulator, and ``lagged`` (S,) flights fly one period late. A ``Recorder`` keeps what the
    networks saw (behind the hold) and answered.
    """
    thetas = np.atleast_2d(thetas)
    p, s = len(thetas), len(scenarios)
    ctrl = pv.controller(thetas, np.repeat(np.arange(p), s))
    if recorder is not None:
        ctrl = _Recording(ctrl, recorder)
    return fly_controller(ctrl, p, scenarios, vehicle, sonar, hold_periods, objective, seed, lagged)


def fly_controller(controller, members: int, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
                   hold_periods: int, objective: Objective, seed: int, lagged=None) -> tuple[np.ndarray, EpisodeBatch]:
    """``fly`` for any controller of ``members`` x S vehicles (member-major): scores (members, S), the batch."""
    ctrl, flights, clean = stage_stack(controller, members, scenarios, vehicle, sonar, hold_periods, seed, lagged)
    batch = run_episodes(flights, ctrl, vehicle, clean, seed=seed, path_ratio=False)
    return flight_scores(batch, objective, vehicle).reshape(members, len(scenarios)), batch


def stage_stack(controller, members: int, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
                hold_periods: int, seed: int, lagged=None) -> tuple:
    """What ``fly_controller`` hands the simulator: the controller behind the hold, the common faults and the
    lag; the members x S flights with their currents only; the sonar without faults of its own. The stage
    flies without the drift correction (no velocity over ground): trained through it, seeds 0-2 lost goals and
    gained collisions in the fault sweep and on the edge set (docs/training.md)."""
    ctrl = HeldController(controller, SonarHold(sonar.range_m, vehicle.dt_s, hold_periods))
    ctrl = _with_common_faults(ctrl, scenarios, members, sonar, seed)
    if lagged is not None:
        ctrl = Lagged(ctrl, np.tile(lagged, members))
    clean = dataclasses.replace(sonar, noise_std_m=0.0, dropout_prob=0.0, spurious_prob=0.0)
    return ctrl, _current_only(scenarios) * members, clean


def _with_common_faults(controller, scenarios, members, sonar: SonarConfig, seed: int) -> CommonFaults:
    return CommonFaults(controller, *fault_levels(scenarios, sonar), members, sonar, seed)


def _current_only(scenarios) -> list[Scenario]:
    """The scenarios with their sonar faults removed (``CommonFaults`` draws them) and their current kept."""
    return [dataclasses.replace(s, disturbance=dataclasses.replace(s.disturbance, noise_std_m=0.0, dropout_prob=0.0,
                                                                      spurious_prob=0.0)) for s in scenarios]


def validation_score(model: AUVController, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
                     hold_periods: int, cfg: ClosedLoopConfig) -> dict:
    """The model flown as it ships (the compact graph behind the hold) on ``validation_flights``, as the stage
    judges its estimates (with the training's noise rule, ``training_sonar``): the mean ``Objective``, the
    outcome counts and each flight's score (``flight_scores``)."""
    return validation_scores([model], scenarios, vehicle, sonar, hold_periods, cfg)[0]


def validation_scores(models: list[AUVController], scenarios: list[Scenario], vehicle: VehicleParams,
                      sonar: SonarConfig, hold_periods: int, cfg: ClosedLoopConfig) -> list[dict]:
    """``validation_score`` of each model, the zero-order ones flown side by side as the members of one batch
    (the same fault draws for each, so each scores as it would alone)."""
    return submit_validation(models, scenarios, vehicle, sonar, hold_periods, cfg).result()


def submit_validation(models: list[AUVController], scenarios: list[Scenario], vehicle: VehicleParams,
                      sonar: SonarConfig, hold_periods: int, cfg: ClosedLoopConfig, background=None) -> Future:
    """``validation_scores`` as a Future: flown by ``background`` (a ``fnn_torch.background.Background``) while
    the caller goes on, when the models fly side by side; else here, now."""
    flights, lagged = validation_flights(scenarios, cfg)
    sonar = training_sonar(sonar, cfg.faults)
    pvs = [None if m.net_config.order else ParameterVector(m, cfg) for m in models]
    graph = side_by_side(pvs)
    if graph is not None:
        graph.member = np.repeat(np.arange(len(models)), len(flights))
        job = (graph, len(models), flights, lagged, vehicle, sonar, hold_periods, cfg.objective, cfg.seed)
        return (background.submit if background is not None else run_here)(fly_summaries, *job)
    return run_here(_one_at_a_time, models, pvs, flights, lagged, vehicle, sonar, hold_periods, cfg)


def _one_at_a_time(models, pvs, flights, lagged, vehicle, sonar, hold_periods, cfg) -> list[dict]:
    """``fly_summaries`` of each model alone: a first-order model flies as the torch module."""
    from fnn_torch.models.auv import TorchController

    out = []
    for m, pv in zip(models, pvs, strict=True):
        ctrl = TorchController(m) if pv is None else pv.controller(np.zeros((1, pv.n)))
        out += fly_summaries(ctrl, 1, flights, lagged, vehicle, sonar, hold_periods, cfg.objective, cfg.seed)
    return out


def side_by_side(pvs: list[ParameterVector | None]):
    """One numpy graph holding the start of every vector as a member, or None when they cannot share one: no
    vectors, a first-order model (None) among them, or graphs that differ in more than their parameters."""
    if not pvs or None in pvs or not all(_same_structure(pvs[0].graph, pv.graph) for pv in pvs):
        return None
    params = [pv.decode(np.zeros((1, pv.n))) for pv in pvs]
    graph = pvs[0].graph
    graph.set_params(np.concatenate([c for c, _, _ in params]), np.concatenate([s for _, s, _ in params]),
                     [np.concatenate([w[k] for _, _, w in params]) for k in range(len(params[0][2]))])
    return graph


def _same_structure(a, b) -> bool:
    """Whether numpy graphs ``a`` and ``b`` differ in their parameters only (rules, limits and envelope alike)."""
    return (np.array_equal(a.select, b.select) and a.units == b.units
            and all(np.array_equal(x, y) for x, y in zip(a.neg_incidence, b.neg_incidence, strict=True))
            and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("lo", "hi", "lift"))
            and (a.min_altitude_m, a.stop, a.limits) == (b.min_altitude_m, b.stop, b.limits)
            and _same_mirror(a, b))


def _same_mirror(a, b) -> bool:
    """Whether numpy graphs ``a`` and ``b`` fly the same mirror images and the same fixed tie-break networks
    (``models.mirror``): a population shares them, its members differ only in the networks' parameters."""
    return (np.array_equal(a.coef, b.coef) and a.images == b.images and len(a.residuals) == len(b.residuals)
            and all(np.array_equal(getattr(a, k), getattr(b, k))
                    for k in ("image_select", "image_sign", "image_gather"))
            and all(ra[:2] == rb[:2] and all(np.array_equal(x, y) for x, y in zip(ra[2:], rb[2:], strict=True))
                    for ra, rb in zip(a.residuals, b.residuals, strict=True))
            and _same_caution(a, b))


def _same_caution(a, b) -> bool:
    """Whether numpy graphs ``a`` and ``b`` are bound by the same expert rules (``net.caution``), or both free."""
    if (a.ramp is None) != (b.ramp is None) or len(a.references) != len(b.references):
        return False
    return (a.ramp is None or np.array_equal(a.ramp, b.ramp)) and all(
        ra[:2] == rb[:2] and all(np.array_equal(x, y) if x is not None else y is None
                                 for x, y in zip(ra[2:], rb[2:], strict=True))
        for ra, rb in zip(a.references, b.references, strict=True))


#: what selection reads of each validation flight
OUTCOMES = ("reached", "collided", "timeout", "min_clearance_m")


def fly_outcomes(graph, members: int, flights, lagged, vehicle, sonar, hold_periods, objective, seed
                 ) -> tuple[np.ndarray, dict]:
    """``fly_controller`` of ``members`` parameter sets of one controller (member-major), reduced to what
    selection reads: scores (members, S) and each of ``OUTCOMES`` (members, S). A module-level function, so
    a ``Background`` can run it."""
    scores, batch = fly_controller(graph, members, flights, vehicle, sonar, hold_periods, objective, seed, lagged)
    return scores, {k: batch.metrics[k].reshape(members, -1) for k in OUTCOMES}


def fly_summaries(graph, members: int, flights, lagged, vehicle, sonar, hold_periods, objective, seed) -> list[dict]:
    """``fly_outcomes`` summed up per member: the mean score and the outcome counts, and each flight's score
    (``flight_scores``, for paired comparisons)."""
    scores, m = fly_outcomes(graph, members, flights, lagged, vehicle, sonar, hold_periods, objective, seed)
    return [{"score": float(scores[p].mean()), "success": float(m["reached"][p].mean()),
             "collisions": int(m["collided"][p].sum()), "timeouts": int(m["timeout"][p].sum()),
             "flights": len(flights), "flight_scores": tuple(scores[p].tolist())} for p in range(members)]


def flies_better(a: dict, b: dict, z: float = 2.0) -> bool:
    """Whether summary ``a`` (``fly_summaries``) beats ``b`` on the same flights by more than ``z`` standard
    errors of the paired difference of their flight scores: not a win of the draws."""
    x, y = np.asarray(a["flight_scores"], dtype=float), np.asarray(b["flight_scores"], dtype=float)
    if x.shape != y.shape or x.ndim != 1 or len(x) < 2:
        raise ValueError(f"flies_better: the two summaries must score the same flights, two or more; got "
                         f"{x.shape} and {y.shape}")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("flies_better: a flight score is not finite")
    d = x - y
    se = float(d.std(ddof=1) / np.sqrt(len(d)))
    return float(d.mean()) > max(z * se, 1e-9)  # a gain of rounding is no gain


class Recorder:
    def __init__(self) -> None:
        self.steps: list[tuple[np.ndarray, ...]] = []

    def samples(self, n_steps, flights) -> tuple[np.ndarray, ...]:
        """(sonar, target, speed, command, flight index) over the steps flown by ``flights``."""
        parts = [[], [], [], [], []]
        for t, arrays in enumerate(self.steps):
            sel = flights[n_steps[flights] > t]
            for part, a in zip(parts, (*arrays, sel), strict=True):
                part.append(a[sel] if a is not sel else sel)
        return tuple(np.concatenate(p) for p in parts)


class _Recording(PassesAltitude):
    """A controller that records what it was given and what it answered."""

    def __init__(self, controller, recorder: Recorder) -> None:
        self.controller, self.recorder = controller, recorder

    def reset(self, ctx=None) -> None:
        self.recorder.steps.clear()

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        command = self.controller(sonar, target_angle, speed, *altitude, **velocity)
        self.recorder.steps.append((np.asarray(sonar, float), np.asarray(target_angle, float),
                                    np.asarray(speed, float), np.asarray(command, float)))
        return command
