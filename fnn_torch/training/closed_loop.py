"""Closed-loop training: the three networks' c, sigma and w optimised on flights, not on labels.

Imitation fits a teacher that sees what the sonars cannot, so a better fit can fly worse. Here every
candidate parameter vector is flown, exactly as it ships (the compact graph's math, ``export.reference``,
behind the ``SonarHold``), in freshly generated typical worlds with faults drawn per flight, and scored by
``Objective``. Two methods:

- ``cmaes``: CMA-ES (Hansen 2016; the ``cma`` package, diagonal covariance for ~700 parameters) over the
  parameter vector, each generation's population flown as one batched simulator run;
- ``filtered``: reward-filtered imitation: fly perturbed controllers, keep in every world the best flight
  that did not collide, and refit the networks to its commands with ``fit`` (the hybrid rule), iterate.

The vector is the deviation from the start (expert or imitation) in fixed scales per parameter kind, so one
step size fits all: centres in u (distances) or degrees (angles), widths as log sigma, consequents in
degrees or m/s. The monotone speed network stays monotone: its consequent grid is projected onto the
monotone grids, and an input's MFs that break the likelihood-ratio order are put back to the start's.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from fnn_torch.data.typical import TypicalConfig, typical_scenarios
from fnn_torch.export.graph import CompactController
from fnn_torch.export.reference import NumpyGraph
from fnn_torch.io import atomic_write_bytes
from fnn_torch.models import monotone
from fnn_torch.models.auv import NETWORKS, AUVController
from fnn_torch.models.layers import inverse_softplus
from fnn_torch.runtime import HeldController, SonarHold
from fnn_torch.sim.episode import EpisodeBatch, run_episodes
from fnn_torch.sim.scenarios import Disturbance, Scenario, clutter
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams

METHODS = ("cmaes", "filtered", "none")


def _check_fields(obj, names, low=0.0, strict=False) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, int | float) and math.isfinite(v)) or (v <= low if strict else v < low):
            raise ValueError(f"{type(obj).__name__}.{name} must be a finite number {'>' if strict else '>='} {low:g}, "
                             f"got {v!r}")


@dataclass(frozen=True)
class Objective:
    """Score of one flight (higher is better); every term but the goal's lies in [0, 1] before its weight.

    J = goal * reached - collision * collided - time * (flight time / time limit)
        - clearance * max(0, margin - smallest clearance of the flight) / margin
        - effort * mean of (|H| / H_max + |P| / P_max) / 2 - progress * (distance left / distance at start)
    """

    goal: float = 1.0  # reaching the goal
    collision: float = 10.0  # heavier than all other terms together: a collision scores below any safe flight
    time: float = 0.5  # time to goal (a timeout flies the whole limit)
    clearance: float = 1.0  # passing closer than margin_m to an obstacle (the flight's closest approach)
    margin_m: float = 5.0
    effort: float = 0.05  # heading and pitch changes
    progress: float = 1.0  # distance still to go when the flight ends without the goal

    def __post_init__(self) -> None:
        _check_fields(self, ("goal", "collision", "time", "clearance", "effort", "progress"))
        _check_fields(self, ("margin_m",), strict=True)
        rest = self.goal + self.time + self.clearance + self.effort + self.progress
        if self.collision <= rest:
            raise ValueError(f"Objective.collision ({self.collision:g}) must exceed the sum of the other weights "
                             f"({rest:g}), so that a collision always scores below any flight without one")


@dataclass(frozen=True)
class FlightFaults:
    """Disturbances drawn per training flight: each kind is present with probability ``prob``, at a level
    uniform up to its maximum."""

    prob: float = 0.5
    noise_max_m: float = 2.0
    dropout_max: float = 0.3
    spurious_max: float = 0.05
    current_max_mps: float = 0.5  # across the track (head-on in the vertical plane)
    latency_prob: float = 0.25  # one control period of latency

    def __post_init__(self) -> None:
        _check_fields(self, ("noise_max_m", "current_max_mps"))
        for name in ("prob", "dropout_max", "spurious_max", "latency_prob"):
            _check_fields(self, (name,))
            if getattr(self, name) > 1:
                raise ValueError(f"FlightFaults.{name} must be a probability in [0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class ClosedLoopConfig:
    """The closed-loop stage (configs/closed_loop/*.yaml)."""

    method: str = "cmaes"  # cmaes | filtered | none
    generations: int = 30  # CMA-ES generations, or filtered-imitation iterations
    popsize: int = 16  # candidates flown per generation
    sigma0: float = 0.5  # initial step, in units of the scales below
    worlds_per_kind: int = 2  # fresh typical worlds of each kind per generation
    clutter_per_generation: int = 4  # fresh seeded clutter fields (the suite's kind of world, other seeds)
    episode_time_s: float = 160.0
    anchor: float = 0.02  # pull towards the start: anchor * mean squared scaled deviation, off the score
    val_every: int = 5  # generations between validation flights of the current estimate
    val_draws: int = 3  # the validation set is flown this many times, each with its own fault draws
    refit_epochs: int = 5  # filtered: epochs of fit per iteration
    scale_c_distance: float = 0.1  # u units (1 = S_c)
    scale_c_angle_deg: float = 5.0
    scale_log_sigma: float = 0.15
    scale_w_deg: float = 1.0  # heading and pitch consequents
    scale_w_mps: float = 0.25  # speed consequents
    objective: Objective = field(default_factory=Objective)
    faults: FlightFaults = field(default_factory=FlightFaults)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"ClosedLoopConfig.method must be one of {METHODS}, got {self.method!r}")
        for name in ("generations", "popsize", "worlds_per_kind", "val_every", "val_draws", "refit_epochs"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"ClosedLoopConfig.{name} must be an integer >= 1, got {v!r}")
        if int(self.clutter_per_generation) != self.clutter_per_generation or self.clutter_per_generation < 0:
            raise ValueError(f"ClosedLoopConfig.clutter_per_generation must be an integer >= 0, got "
                             f"{self.clutter_per_generation!r}")
        if self.popsize < 2:
            raise ValueError(f"ClosedLoopConfig.popsize must be >= 2, got {self.popsize}")
        _check_fields(self, ("sigma0", "episode_time_s", "scale_c_distance", "scale_c_angle_deg", "scale_log_sigma",
                             "scale_w_deg", "scale_w_mps"), strict=True)
        _check_fields(self, ("anchor",))


# ---- scoring ---------------------------------------------------------------------------------------------

def flight_scores(batch: EpisodeBatch, objective: Objective, vehicle: VehicleParams) -> np.ndarray:
    """``Objective`` of every flight in ``batch``, (N,)."""
    m, o = batch.metrics, objective
    steps = np.arange(len(batch.command))[:, None]
    alive = steps < batch.n_steps[None, :]  # (T, N)
    flown = np.maximum(batch.n_steps, 1)
    limit = np.array([s.max_time_s for s in batch.scenarios])
    t_frac = np.clip(batch.n_steps * batch.dt_s / limit, 0.0, 1.0)
    close = np.clip((o.margin_m - m["min_clearance_m"]) / o.margin_m, 0.0, 1.0)
    lim = np.array([vehicle.max_heading_change_deg, vehicle.max_pitch_change_deg])
    effort = np.clip(np.abs(np.nan_to_num(batch.command[..., :2])) / lim, 0.0, 1.0).mean(axis=2)
    effort = np.where(alive, effort, 0.0).sum(axis=0) / flown
    start = np.array([s.start for s in batch.scenarios])
    goal = np.array([s.goal for s in batch.scenarios])
    end = batch.pos[batch.n_steps, np.arange(len(goal))]
    left = np.clip(np.linalg.norm(end - goal, axis=1) / np.maximum(np.linalg.norm(start - goal, axis=1), 1e-9), 0, 1)
    left = np.where(m["reached"], 0.0, left)
    return (o.goal * m["reached"] - o.collision * m["collided"] - o.time * t_frac - o.clearance * close
            - o.effort * effort - o.progress * left)


# ---- the parameter vector ----------------------------------------------------------------------------------

class ParameterVector:
    """theta (n,) <-> the three networks' c, sigma, w, as deviations from the start in fixed scales.

    Layout: [c of the K membership units, log sigma of the K units, w_heading, w_pitch, w_speed], the units
    in the compact graph's order; only the parameters of ``networks`` are in the vector, the others stay
    at the start.
    """

    def __init__(self, model: AUVController, cfg: ClosedLoopConfig, networks=tuple(NETWORKS)) -> None:
        self.graph = NumpyGraph(CompactController(model.eval()))
        self.c0, self.sigma0 = self.graph.c[0].copy(), 1.0 / self.graph.inv_sigma[0]
        self.w0 = [w[0].copy() for w in self.graph.w]
        self.units = [(name, i, j) for name, (inputs, _) in NETWORKS.items() for i in range(len(inputs))
                      for j in range(model.nets[name].config.n_mfs[i])]
        angle = np.array([NETWORKS[n][0][i].startswith("T_") for n, i, _ in self.units])
        scale_w = {"heading": cfg.scale_w_deg, "pitch": cfg.scale_w_deg, "speed": cfg.scale_w_mps}
        self.scale = np.concatenate([np.where(angle, cfg.scale_c_angle_deg, cfg.scale_c_distance),
                                     np.full(len(self.units), cfg.scale_log_sigma),
                                     *[np.full(len(w), scale_w[n]) for n, w in zip(NETWORKS, self.w0, strict=True)]])
        k = len(self.units)
        self.sizes = [k, k, *(len(w) for w in self.w0)]
        unit_net = [n for n, _, _ in self.units]
        owner = np.array(unit_net * 2 + [n for n, w in zip(NETWORKS, self.w0, strict=True) for _ in range(len(w))])
        self.networks = tuple(networks)
        self.active = np.isin(owner, list(networks))  # the parameters of the networks being trained
        self.floor = np.array([float(model.nets[n].membership.sigma_floor[i, 0]) for n, i, _ in self.units])
        speed = model.nets["speed"]
        self.monotone = speed.config.monotone if speed.config.monotone and any(speed.config.monotone) else None
        self.speed_grid = (*speed.config.n_mfs, 1)
        self.speed_units = [[u for u, (n, i, _) in enumerate(self.units) if n == "speed" and i == inp]
                            for inp in range(speed.n_in)]
        self.speed_ends = np.array(speed.config.ranges, dtype=float)  # (n_in, 2)

    @property
    def n(self) -> int:
        return int(self.active.sum())

    def decode(self, theta) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """c (P, K), sigma (P, K), w [3 x (P, R_k)] of the parameter vectors theta (P, n), made feasible."""
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        full = np.zeros((len(theta), self.scale.size))
        full[:, self.active] = theta
        parts = np.split(full * self.scale, np.cumsum(self.sizes)[:-1], axis=1)
        c = self.c0 + parts[0]
        sigma = np.maximum(self.sigma0 * np.exp(parts[1]), 1.01 * self.floor)
        w = [w0 + dw for w0, dw in zip(self.w0, parts[2:], strict=True)]
        if self.monotone is not None:
            for p in range(len(theta)):
                grid = monotone.project(w[2][p].reshape(self.speed_grid), self.monotone, sweeps=10)
                w[2][p] = monotone.minorant(grid, self.monotone).ravel()
                for inp, units in enumerate(self.speed_units):  # MFs that break the order go back to the start's
                    if self.monotone[inp] and _mlr_broken(c[p, units], sigma[p, units], self.speed_ends[inp]):
                        c[p, units], sigma[p, units] = self.c0[units], self.sigma0[units]
        return c, sigma, w

    def controller(self, theta, member=None) -> NumpyGraph:
        """The numpy graph flying the parameter vectors theta (P, n); vehicle k flies member[k]."""
        self.graph.set_params(*self.decode(theta))
        self.graph.member = None if member is None else np.asarray(member, dtype=np.intp)
        return self.graph

    @torch.no_grad()
    def load_into(self, model: AUVController, theta) -> None:
        """Write the (feasible) parameters of one vector theta (n,) into the torch model."""
        c, sigma, w = self.decode(theta)
        for u, (name, i, j) in enumerate(self.units):
            if name not in self.networks:  # left exactly as it is (a round trip through sigma would round)
                continue
            mf = model.nets[name].membership
            mf.c[i, j] = float(c[0, u])
            mf.sigma_raw[i, j] = inverse_softplus(torch.tensor(sigma[0, u] - self.floor[u], dtype=torch.float64))
        for name, wk in zip(NETWORKS, w, strict=True):
            if name in self.networks:
                model.nets[name].w.copy_(torch.as_tensor(wk[0], dtype=model.nets[name].w.dtype)[:, None])

    def encode(self, model: AUVController) -> np.ndarray:
        """The vector (n,) of a model with the same structure (its deviation from this vector's start)."""
        g = NumpyGraph(CompactController(model.eval()))
        dev = [g.c[0] - self.c0, np.log(1.0 / g.inv_sigma[0] / self.sigma0), *[w[0] - w0 for w, w0 in
                                                                              zip(g.w, self.w0, strict=True)]]
        return (np.concatenate(dev) / self.scale)[self.active]


def _mlr_broken(c, sigma, ends) -> bool:
    """Adjacent MFs of one input miss the likelihood-ratio order at either end (``FuzzyNeuralNetwork``)."""
    slope = (ends[:, None] - c[None]) / sigma[None] ** 2  # (2, m)
    return bool((slope[:, 1:] - slope[:, :-1] > 0).any())


# ---- flights -----------------------------------------------------------------------------------------------

def training_flights(cfg: ClosedLoopConfig, generation: int) -> tuple[list[Scenario], np.ndarray]:
    """Fresh worlds for one generation, each with its own fault draw; and which flights lag a period.

    ``worlds_per_kind`` typical worlds of every kind (``data.typical``) and ``clutter_per_generation`` clutter
    fields (``scenarios.clutter`` with 6-14 obstacles), all seeded by (cfg.seed, generation) in a stream of
    their own: the clutter seeds start at 10^6, far from the suite's (0-7) and the validation set's (100-105).
    """
    seed = 1_000_003 * (cfg.seed + 1) + 7919 * generation
    worlds = typical_scenarios(TypicalConfig(seed=seed, worlds_per_kind=cfg.worlds_per_kind, vehicles_per_world=1,
                                             episode_time_s=cfg.episode_time_s))
    rng = np.random.default_rng(seed)
    for k in range(cfg.clutter_per_generation):
        field_seed = 1_000_000 * (cfg.seed + 1) + 100 * generation + k
        worlds.append(dataclasses.replace(clutter(field_seed, int(rng.integers(6, 15))),
                                          max_time_s=cfg.episode_time_s + 40.0))
    f = cfg.faults
    out = []
    for s in worlds:
        on = rng.random(4) < f.prob
        level = rng.random(4)
        side = rng.choice([-1.0, 1.0])
        current = on[3] * level[3] * f.current_max_mps
        d = Disturbance(noise_std_m=on[0] * level[0] * f.noise_max_m, dropout_prob=on[1] * level[1] * f.dropout_max,
                        spurious_prob=on[2] * level[2] * f.spurious_max,
                        current_mps=(-current, 0.0, 0.0) if s.plane == "vertical" else (0.0, side * current, 0.0))
        out.append(dataclasses.replace(s, disturbance=d))
    return out, rng.random(len(out)) < f.latency_prob


class Lagged:
    """``controller`` with one control period of latency on the vehicles where ``lagged`` is True: they fly
    the previous command (course and speed held on the first period), as ``run_episodes(latency_steps=1)``."""

    def __init__(self, controller, lagged) -> None:
        self.controller, self.lagged = controller, np.asarray(lagged, dtype=bool)
        self.pending = None

    def reset(self, ctx=None) -> None:
        self.pending = None
        if hasattr(self.controller, "reset"):
            self.controller.reset(ctx)

    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        command = np.asarray(self.controller(sonar, target_angle, speed), dtype=float)
        if self.pending is None:
            self.pending = np.column_stack([np.zeros((len(command), 2)), np.asarray(speed, float)[:, 0]])
        out = np.where(self.lagged[:, None], self.pending, command)
        self.pending = command
        return out


class CommonFaults:
    """Sonar faults applied before ``controller``, drawn once per flight and step and shared by every member
    of the population (common random numbers: candidates are ranked on the same draws, not on luck).

    ``noise_std_m``, ``dropout_prob``, ``spurious_prob`` (S,) per flight; the batch is P members x S flights.
    """

    def __init__(self, controller, noise_std_m, dropout_prob, spurious_prob, members: int, sonar: SonarConfig,
                 seed: int) -> None:
        self.controller, self.members, self.sonar, self.seed = controller, members, sonar, seed
        self.levels = [np.asarray(a, dtype=float) for a in (noise_std_m, dropout_prob, spurious_prob)]
        self.t = 0

    def reset(self, ctx=None) -> None:
        self.t = 0
        if hasattr(self.controller, "reset"):
            self.controller.reset(ctx)

    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        rng = np.random.default_rng((self.seed, self.t))
        self.t += 1
        s = len(self.levels[0])
        draws = [np.tile(a, (self.members, 1)) for a in (rng.standard_normal((s, 5)), rng.random((s, 5)),
                                                         rng.uniform(0.0, self.sonar.spurious_max_m, (s, 5)),
                                                         rng.random((s, 5)))]
        noise, dropout, spurious = (np.tile(a, self.members)[:, None] for a in self.levels)
        d = self.sonar.range_m
        out = np.clip(sonar + noise * draws[0], 0.0, d)  # as sim.sonar.apply_faults, on shared draws
        out = np.where(draws[1] < spurious, np.minimum(out, draws[2]), out)
        out = np.where(draws[3] < dropout, d, out)
        return self.controller(out, target_angle, speed)


def fly(pv: ParameterVector, thetas, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
        hold_periods: int, objective: Objective, seed: int, lagged=None, recorder=None
        ) -> tuple[np.ndarray, EpisodeBatch]:
    """Every parameter vector (P, n) in every scenario (S), as one batched run: scores (P, S) and the batch.

    Each scenario's sonar faults are drawn by ``CommonFaults``, the same for every member; its current
    stays with the simulator, and ``lagged`` (S,) flights fly one period late. A ``_Recorder`` keeps what the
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
    p, s = members, len(scenarios)
    ctrl = HeldController(controller, SonarHold(sonar.range_m, vehicle.dt_s, hold_periods))
    ctrl = _with_common_faults(ctrl, scenarios, p, sonar, seed)
    if lagged is not None:
        ctrl = Lagged(ctrl, np.tile(lagged, p))
    clean = dataclasses.replace(sonar, noise_std_m=0.0, dropout_prob=0.0, spurious_prob=0.0)
    batch = run_episodes(_current_only(scenarios) * p, ctrl, vehicle, clean, seed=seed, path_ratio=False)
    return flight_scores(batch, objective, vehicle).reshape(p, s), batch


def _with_common_faults(controller, scenarios, members, sonar: SonarConfig, seed: int) -> CommonFaults:
    d = [s.disturbance for s in scenarios]
    noise = [np.hypot(x.noise_std_m, sonar.noise_std_m) for x in d]
    dropout = [1 - (1 - x.dropout_prob) * (1 - sonar.dropout_prob) for x in d]
    spurious = [1 - (1 - x.spurious_prob) * (1 - sonar.spurious_prob) for x in d]
    return CommonFaults(controller, noise, dropout, spurious, members, sonar, seed)


def _current_only(scenarios) -> list[Scenario]:
    """The scenarios with their sonar faults removed (``CommonFaults`` draws them) and their current kept."""
    return [dataclasses.replace(s, disturbance=dataclasses.replace(s.disturbance, noise_std_m=0.0, dropout_prob=0.0,
                                                                      spurious_prob=0.0)) for s in scenarios]


def validation_score(model: AUVController, scenarios: list[Scenario], vehicle: VehicleParams, sonar: SonarConfig,
                     hold_periods: int, objective: Objective, seed: int = 0) -> dict:
    """The model flown once in every scenario as it ships (the compact graph behind the hold): the mean
    ``Objective`` and the outcome rates."""
    if model.net_config.order == 0:
        pv = ParameterVector(model, ClosedLoopConfig())
        ctrl = pv.controller(np.zeros((1, pv.n)))
    else:
        from fnn_torch.models.auv import TorchController

        ctrl = TorchController(model)
    scores, batch = fly_controller(ctrl, 1, scenarios, vehicle, sonar, hold_periods, objective, seed)
    m = batch.metrics
    return {"score": float(scores.mean()), "success": float(m["reached"].mean()),
            "collision": float(m["collided"].mean()), "timeout": float(m["timeout"].mean()), "flights": len(scenarios)}


# ---- the stage -----------------------------------------------------------------------------------------------

STATE = "closed_loop.pkl"


def train_closed_loop(model: AUVController, cfg: ClosedLoopConfig, vehicle: VehicleParams, sonar: SonarConfig,
                      hold_periods: int, validation: list[Scenario], out: Path, log=print, progress=None,
                      fit_config=None, networks=tuple(NETWORKS)) -> dict:
    """Run the stage from the parameters in ``model`` and load the result into it; returns its history.

    After every generation the stage's state goes to ``out/closed_loop.pkl`` (atomically), and a call with
    that file present continues from it: every draw is seeded by the generation, so a resumed stage ends
    where an uninterrupted one would. The result is the estimate (CMA-ES mean, or the refit networks) that
    scored best on ``validation`` (flown ``val_draws`` times) among those flown there every ``val_every``
    generations that collided no more often than the start; the start itself (generation 0) included.
    ``fit_config`` (a ``FitConfig``) sets the refit of the filtered method; only ``networks`` are trained.
    """
    pv = ParameterVector(model, cfg, networks)
    path = out / STATE
    state = pickle.loads(path.read_bytes()) if path.is_file() else None
    if state is not None:
        if state.get("format") != "fnn_torch.closed_loop/1" or state.get("n") != pv.n:
            raise ValueError(f"{path} is not the closed-loop state of this run")
        log(f"closed loop: resuming after generation {state['generation']}")
    else:
        state = {"format": "fnn_torch.closed_loop/1", "n": pv.n, "generation": 0, "history": [], "validation": [],
                 "best": (-np.inf, np.zeros(pv.n), 0), "search": _new_search(cfg, pv), "steps": 0}
    start = np.zeros(pv.n)

    def validate(g: int, theta) -> None:
        flights = list(validation) * cfg.val_draws  # each repeat with its own fault draws
        scores, batch = fly(pv, np.stack([start, theta]), flights, vehicle, sonar, hold_periods, cfg.objective,
                            seed=cfg.seed)
        hit = batch.metrics["collided"].reshape(2, -1).sum(axis=1)
        row = {"generation": g, "val_score": float(scores[1].mean()), "val_start": float(scores[0].mean()),
               "val_success": float(batch.metrics["reached"].reshape(2, -1)[1].mean()),
               "val_collisions": int(hit[1]), "val_collisions_start": int(hit[0])}
        state["validation"].append(row)
        # safety first: an estimate is kept only if it collides no more often than the start did
        if hit[1] <= hit[0] and row["val_score"] > state["best"][0]:
            state["best"] = (row["val_score"], np.array(theta, dtype=float), g)
        log(f"closed loop, generation {g}: validation score {row['val_score']:+.3f} (start {row['val_start']:+.3f}), "
            f"success {row['val_success']:.2f}, collisions {hit[1]} (start {hit[0]}) in {len(flights)} "
            "flights")

    if not state["validation"]:
        validate(0, start)
    t0 = time.perf_counter()
    step = _cmaes_generation if cfg.method == "cmaes" else _filtered_iteration
    for g in range(state["generation"], cfg.generations):
        scenarios, lagged = training_flights(cfg, g)
        row = step(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold_periods, g, model, fit_config)
        row.update(generation=g + 1, seconds=time.perf_counter() - t0)
        state["history"].append(row)
        state["generation"] = g + 1
        if (g + 1) % cfg.val_every == 0 or g + 1 == cfg.generations:
            validate(g + 1, state["search"]["theta"])
        if progress is not None:
            progress(row, cfg.generations)
        atomic_write_bytes(path, pickle.dumps(state))
    best_score, best, chosen = state["best"]
    if chosen > 0:  # the start itself stays exactly as it was
        pv.load_into(model, best)
    log(f"closed loop: kept the estimate of generation {chosen} (validation score {best_score:+.3f}); "
        f"{state['steps']:,} vehicle-steps flown")
    return {"history": state["history"], "validation": state["validation"], "chosen_generation": chosen,
            "vehicle_steps": state["steps"], "method": cfg.method}


def _new_search(cfg: ClosedLoopConfig, pv: ParameterVector) -> dict:
    search = {"theta": np.zeros(pv.n)}
    if cfg.method == "cmaes":
        import cma

        search["es"] = cma.CMAEvolutionStrategy(np.zeros(pv.n), cfg.sigma0, {
            "popsize": cfg.popsize, "randn": _randn, "CMA_diagonal": True, "verbose": -9})
    return search


def _randn(*shape) -> np.ndarray:
    """pycma's normal draws, from numpy's global generator, which each generation seeds; a module function, so
    a pickled (resumed) search still draws from it rather than from a copy of the generator."""
    return np.random.standard_normal(shape)  # noqa: NPY002


def _anchored(cfg, thetas, scores) -> np.ndarray:
    return scores.mean(axis=1) - cfg.anchor * np.mean(np.atleast_2d(thetas) ** 2, axis=1)


def _cmaes_generation(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold, g, model, fit_config) -> dict:
    es = state["search"]["es"]
    np.random.seed(cfg.seed * 100_003 + g)  # noqa: NPY002 (pycma draws from numpy's global generator)
    x = np.array(es.ask())
    thetas = np.vstack([np.zeros(pv.n), es.mean, x])
    scores, batch = fly(pv, thetas, scenarios, vehicle, sonar, hold, cfg.objective, seed=cfg.seed + g, lagged=lagged)
    es.tell(list(x), list(-_anchored(cfg, x, scores[2:])))
    state["search"]["theta"] = np.array(es.mean, dtype=float)
    state["steps"] += int(batch.n_steps.sum())
    return _row(scores, batch, len(scenarios), es.sigma)


def _row(scores, batch, s, step_size) -> dict:
    m = batch.metrics
    return {"train_start": float(scores[0].mean()), "train_estimate": float(scores[1].mean()),
            "train_best": float(scores[2:].mean(axis=1).max()), "train_population": float(scores[2:].mean()),
            "collision_start": float(m["collided"][:s].mean()),
            "collision_estimate": float(m["collided"][s:2 * s].mean()),
            "step_size": float(step_size), "vehicle_steps": int(batch.n_steps.sum())}


def _filtered_iteration(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold, g, model, fit_config) -> dict:
    """Fly the current estimate and ``popsize`` perturbations of it; per world keep the best flight without a
    collision, and refit each network to the commands of the kept flights (what the controller saw, held)."""
    from fnn_torch.sim.vehicle import PLANES
    from fnn_torch.training.fit import FitConfig, fit
    from fnn_torch.training.pipeline import TRAIN_PLANES

    rng = np.random.default_rng(cfg.seed * 100_003 + g)
    theta = state["search"]["theta"]
    thetas = np.vstack([np.zeros(pv.n), theta, theta + cfg.sigma0 * rng.standard_normal((cfg.popsize, pv.n))])
    recorder = _Recorder()
    scores, batch = fly(pv, thetas, scenarios, vehicle, sonar, hold, cfg.objective, seed=cfg.seed + g, lagged=lagged,
                        recorder=recorder)
    s = len(scenarios)
    collided = batch.metrics["collided"].reshape(len(thetas), s)
    cand = np.where(collided[1:], -np.inf, scores[1:])  # the estimate itself and its perturbations
    keep = 1 + np.argmax(cand, axis=0)  # (S,) member kept per world
    kept = (keep * s + np.arange(s))[np.isfinite(cand.max(axis=0))]
    sonar_in, target, speed, command, flight = recorder.samples(batch.n_steps, kept)
    plane = np.array([PLANES.index(sc.plane) for sc in scenarios])[flight % s]
    work = _copy_with(pv, model, theta)
    feats = work.features(*(torch.as_tensor(a, dtype=torch.float32) for a in (sonar_in, target, speed)))
    refit = dataclasses.replace(fit_config or FitConfig(method="hybrid"), epochs=cfg.refit_epochs, seed=cfg.seed + g)
    for name, (_, col) in NETWORKS.items():
        if name not in pv.networks:
            continue
        rows = np.isin(plane, [PLANES.index(p) for p in TRAIN_PLANES[name]])
        if rows.sum() >= 20:
            y = torch.as_tensor(command[rows, col], dtype=torch.float32)
            fit(work.nets[name], feats[name][rows], y, config=refit)
    state["search"]["theta"] = pv.encode(work)
    state["steps"] += int(batch.n_steps.sum())
    return _row(scores, batch, s, cfg.sigma0)


def _copy_with(pv: ParameterVector, model: AUVController, theta) -> AUVController:
    import copy

    work = copy.deepcopy(model)
    pv.load_into(work, theta)
    return work


class _Recorder:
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


class _Recording:
    """A controller that records what it was given and what it answered."""

    def __init__(self, controller, recorder: _Recorder) -> None:
        self.controller, self.recorder = controller, recorder

    def reset(self, ctx=None) -> None:
        self.recorder.steps.clear()

    def __call__(self, sonar, target_angle, speed) -> np.ndarray:
        command = self.controller(sonar, target_angle, speed)
        self.recorder.steps.append((np.asarray(sonar, float), np.asarray(target_angle, float),
                                    np.asarray(speed, float), np.asarray(command, float)))
        return command
