"""The closed-loop stage: CMA-ES generations or filtered-imitation iterations, validation, resume."""

from __future__ import annotations

import dataclasses
import functools
import time
from pathlib import Path

import numpy as np
import torch

from fnn_torch.background import Background
from fnn_torch.models.auv import NETWORKS, AUVController
from fnn_torch.sim.scenarios import Scenario
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.closed_loop import replay
from fnn_torch.training.closed_loop import state as saved
from fnn_torch.training.closed_loop.config import ClosedLoopConfig
from fnn_torch.training.closed_loop.flights import (
    Recorder,
    fly,
    fly_outcomes,
    training_flights,
    training_sonar,
    validation_flights,
)
from fnn_torch.training.closed_loop.vector import ParameterVector

STATE = saved.STATE


def train_closed_loop(model: AUVController, cfg: ClosedLoopConfig, vehicle: VehicleParams, sonar: SonarConfig,
                      hold_periods: int, validation: list[Scenario], out: Path, log=print, progress=None,
                      fit_config=None, networks=tuple(NETWORKS), background: Background | None = None,
                      reference: AUVController | None = None) -> dict:
    """Run the stage from the parameters in ``model`` and load the result into it; returns its history.

    After every generation the stage's state goes to ``out/closed_loop.npz`` (``state``: data, never a
    pickle), and a call with that state present continues from it: every draw is seeded by the
    generation, so a resumed stage ends where an uninterrupted one would. The result is the estimate (CMA-ES
    mean, or the refit networks) that scored best on ``validation`` (``validation_flights``) among those flown
    there every ``val_every`` generations that collided no more often than the start (and, with
    ``cfg.safety_percentile``, came no closer to obstacles at that percentile of the flights); the start itself
    (generation 0) included, and with ``cfg.average_last`` > 1 the mean of the last that many such estimates
    (under the last generation's number).
    ``fit_config`` (a ``FitConfig``) sets the refit of the filtered method; only ``networks`` are trained.
    ``background`` flies the validation flights while the generations go on (None: here, in turn with them);
    the results are recorded in generation order either way, so they are the same. ``reference`` (a model of
    the start's structure; default: the start) sets the open-water commands that every candidate flies
    (``cfg.exact_open_water``; the start is pinned to them first) or that the pursuit term holds to.
    """
    sonar = training_sonar(sonar, cfg.faults)  # the faults drawn as training draws them
    pv = search_vector(model, cfg, networks, reference)
    reshaped = cfg.exact_open_water or cfg.mirror or cfg.mirror_vertical  # the start itself is moved
    if reshaped:  # the model holds the start from now on (and ships it if nothing beats it)
        pv.load_into(model, np.zeros(pv.n))
    if cfg.pursuit:
        pv.open_water(sonar.range_m, vehicle.max_speed_mps, reference)
    state = saved.load(out, pv.n, world=functools.lru_cache(maxsize=None)(
        lambda born, index: training_flights(cfg, born)[0][index]))
    if state is not None:
        log(f"closed loop: resuming after generation {state['generation']}")
        state["search"] = _resumed_search(cfg, pv, state)
    else:
        state = saved.new_state(pv.n)
        state["search"] = _new_search(cfg, pv)
    replaying = cfg.replay_per_generation
    start = np.zeros(pv.n)

    val_flights, val_lagged = validation_flights(validation, cfg)
    # every family validated: judged per family, collisions beyond the noise; else per kind of scenario, any more
    every = cfg.val_every_family
    kinds = [(s.family if every else "") or flight_kind(s.name) for s in val_flights]
    pending = []  # (generation, theta, averaged, Future): asked for in generation order, recorded in it

    def validate(g: int, theta, averaged: bool = False) -> None:
        # the draws are the same for every member (CommonFaults), so the start is flown once, at generation 0;
        # an estimate flies exactly as it would ship: the float32 model holding it, flown from its own
        # parameters (on the REMUS the last bits of a parameter changed validation outcomes)
        flown = pv if g == 0 and not reshaped else pv.shipped(model, theta)
        graph = flown.controller(np.zeros((1, flown.n)))
        pending.append((g, np.array(theta, dtype=float), averaged, flier.submit(
            fly_outcomes, graph, 1, val_flights, val_lagged, vehicle, sonar, hold_periods, cfg.objective, cfg.seed)))

    def collect(wait: bool) -> None:
        while pending and (wait or pending[0][3].done()):
            g, theta, averaged, flown = pending.pop(0)
            scores, outcomes = flown.result()
            record(g, theta, averaged, scores[0], {k: v[0] for k, v in outcomes.items()})
        state["pending"] = [(g, theta, averaged) for g, theta, averaged, _ in pending]  # asked for again on resume

    def record(g: int, theta, averaged: bool, scores, outcomes) -> None:
        hit = int(outcomes["collided"].sum())
        closest = float(np.percentile(np.minimum(outcomes["min_clearance_m"], sonar.range_m), cfg.safety_percentile))
        if g == 0:
            state["val_start"] = (float(scores.mean()), hit, closest)
        start_score, start_hit, start_closest = state["val_start"]
        row = {"generation": g, "averaged": averaged, "val_score": float(scores.mean()), "val_start": start_score,
               "val_success": float(outcomes["reached"].mean()), "val_collisions": hit,
               "val_collisions_start": start_hit, "val_closest_m": closest, "val_closest_start_m": start_closest}
        state["validation"].append(row)
        # safety first: an estimate is kept only if it collides no more often than the start did and (with
        # safety_percentile) comes no closer at that percentile of its flights
        safe = hit <= start_hit and (cfg.safety_percentile == 0 or closest >= start_closest)
        if g == 0:
            state["val_start_flights"] = {k: [bool(x) for x in outcomes[k]] for k in ("collided", "reached")}
        worse = (family_losses(kinds, outcomes, state["val_start_flights"], collision_alpha=0.25 if every else 0.0)
                 if cfg.per_family and g > 0 else [])
        safe = safe and not worse
        row["val_worse_families"] = "; ".join(worse)
        if safe and row["val_score"] > state["best"][0]:
            state["best"] = (row["val_score"], theta, g)
            state["best_averaged"] = averaged
        if not averaged:
            state["validated"].append((g, theta, safe))
        log(f"closed loop, {'the mean of the last validated estimates' if averaged else f'generation {g}'}: "
            f"validation score {row['val_score']:+.3f} (start {start_score:+.3f}), "
            f"success {row['val_success']:.2f}, collisions {hit} (start {start_hit}) in {len(val_flights)} flights"
            + (f", closest approach p{cfg.safety_percentile:g} {closest:.1f} m (start {start_closest:.1f} m)"
               if cfg.safety_percentile else "")
            + (f"; not kept, worse than the start in: {row['val_worse_families']}" if worse
               else f"; in none of the {len(set(kinds))} families worse than the start" if cfg.per_family and g > 0
               else ""))

    flier = background or Background(enabled=False)  # the caller's: it closes it
    for g, theta, averaged in state["pending"]:  # asked for before a stop, not yet recorded
        validate(g, theta, averaged)
    if not state["validation"] and not pending:
        validate(0, start)
    t0 = time.perf_counter()
    step = _cmaes_generation if cfg.method == "cmaes" else _filtered_iteration
    for g in range(state["generation"], cfg.generations):
        fresh, fresh_lagged = training_flights(cfg, g)
        picked = replay.pick(state["replay"], replaying) if replaying else []
        scenarios = fresh + [e["scenario"] for e in picked]
        lagged = np.concatenate([fresh_lagged, np.array([e["lagged"] for e in picked], dtype=bool)])
        scores, batch, step_size = step(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold_periods, g, model,
                                        fit_config)
        state["steps"] += int(batch.n_steps.sum())
        row = _row(scores, batch, len(fresh), step_size)  # the curve: the fresh worlds, as a generalisation estimate
        if replaying:
            state["replay"] = replay.update(state["replay"], picked, fresh, fresh_lagged, _failed(batch, len(scores)),
                                            g, replaying, cfg.replay_times)
        row["replayed"] = len(picked)
        row.update(generation=g + 1, seconds=time.perf_counter() - t0)
        state["history"].append(row)
        state["generation"] = g + 1
        if (g + 1) % cfg.val_every == 0 or g + 1 == cfg.generations:
            validate(g + 1, state["search"]["theta"])
        collect(wait=False)
        if progress is not None:
            progress(row, cfg.generations)
        saved.save(out, state)
    collect(wait=True)
    saved.save(out, state)  # every validation recorded
    if cfg.average_last > 1:  # the mean of the last safe validated estimates, a candidate of its own
        last = [theta for g, theta, safe in state["validated"] if g > 0 and safe][-cfg.average_last:]
        if len(last) > 1:
            validate(cfg.generations, np.mean(last, axis=0), averaged=True)
            collect(wait=True)
    best_score, best, chosen = state["best"]
    if chosen > 0:  # the start itself stays exactly as it was
        pv.load_into(model, best)
    averaged = bool(state["best_averaged"])
    kept = f"the mean of the last {cfg.average_last} validated estimates" if averaged else f"the estimate of " \
        f"generation {chosen}"
    log(f"closed loop: kept {kept} (validation score {best_score:+.3f}); {state['steps']:,} vehicle-steps flown")
    return {"history": state["history"], "validation": state["validation"], "chosen_generation": chosen,
            "chosen_averaged": averaged, "vehicle_steps": state["steps"], "method": cfg.method}


def _new_search(cfg: ClosedLoopConfig, pv: ParameterVector) -> dict:
    search = {"theta": np.zeros(pv.n)}
    if cfg.method == "cmaes":
        import cma

        search["es"] = cma.CMAEvolutionStrategy(np.zeros(pv.n), cfg.sigma0, {
            "popsize": cfg.popsize, "randn": _randn, "CMA_diagonal": True, "verbose": -9})
    return search


def _resumed_search(cfg: ClosedLoopConfig, pv: ParameterVector, state: dict) -> dict:
    """The search of a resumed state: CMA-ES replayed from its record of asked candidates and told fitness
    (each ``ask`` seeded as its generation was), which must end at the saved mean."""
    search = _new_search(cfg, pv)
    if cfg.method != "cmaes":
        search["theta"] = state["search"]["theta"]
        return search
    es = search["es"]
    for g, (asked, told) in enumerate(zip(state["cmaes_asked"], state["cmaes_told"], strict=True)):
        np.random.seed(cfg.seed * 100_003 + g)  # noqa: NPY002 (as _cmaes_generation)
        es.ask()
        es.tell(list(asked), list(told))
    search["theta"] = np.array(es.mean, dtype=float)
    if not np.array_equal(search["theta"], state["search"]["theta"]):
        raise ValueError("the closed-loop state's CMA-ES record does not replay to its saved mean (another "
                         "version of pycma?); start the run again")
    return search


def _randn(*shape) -> np.ndarray:
    """pycma's normal draws, from numpy's global generator, which each generation seeds (a module function:
    the search's options hold no generator of their own)."""
    return np.random.standard_normal(shape)  # noqa: NPY002


def _anchored(cfg, thetas, scores, pv: ParameterVector) -> np.ndarray:
    """A candidate's score: its mean flight objective, less the pulls towards the start (``anchor``) and
    towards the reference's open-water commands (``pursuit``; the expert rules' in the pipeline)."""
    score = scores.mean(axis=1) - cfg.anchor * np.mean(np.atleast_2d(thetas) ** 2, axis=1)
    if cfg.pursuit:
        score = score - cfg.pursuit * pv.open_water_deviation(thetas)
    return score


def _cmaes_generation(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold, g, model, fit_config) -> tuple:
    es = state["search"]["es"]
    np.random.seed(cfg.seed * 100_003 + g)  # noqa: NPY002 (pycma draws from numpy's global generator)
    x = np.array(es.ask())
    thetas = np.vstack([np.zeros(pv.n), es.mean, x])
    scores, batch = fly(pv, thetas, scenarios, vehicle, sonar, hold, cfg.objective, seed=cfg.seed + g, lagged=lagged)
    fitness = -_anchored(cfg, x, scores[2:], pv)
    es.tell(list(x), list(fitness))
    state["cmaes_asked"].append(x)  # the record a resumed stage replays the search from
    state["cmaes_told"].append(np.asarray(fitness, dtype=float))
    state["search"]["theta"] = np.array(es.mean, dtype=float)
    return scores, batch, es.sigma


def _failed(batch, members: int) -> np.ndarray:
    """(members - 1, S): which flights of the estimate and the candidates (every row but the start's) collided
    or missed a goal the start reached: what ``replay`` keeps worlds by. A collision always counts; a miss
    only where the start reached the goal (a goal out of reach in the time is no lesson)."""
    reached = batch.metrics["reached"].astype(bool).reshape(members, -1)
    collided = batch.metrics["collided"].astype(bool).reshape(members, -1)
    return collided[1:] | (~reached[1:] & reached[0])


def _row(scores, batch, fresh: int, step_size) -> dict:
    """The generation's line of ``closed_loop.csv``: scores and collisions on its ``fresh`` worlds (the first of
    each member's flights; replayed worlds are excluded, being chosen for failing), steps over all of them."""
    scores, hit = scores[:, :fresh], batch.metrics["collided"].reshape(len(scores), -1)[:, :fresh]
    return {"train_start": float(scores[0].mean()), "train_estimate": float(scores[1].mean()),
            "train_best": float(scores[2:].mean(axis=1).max()), "train_population": float(scores[2:].mean()),
            "collision_start": float(hit[0].mean()), "collision_estimate": float(hit[1].mean()),
            "step_size": float(step_size), "vehicle_steps": int(batch.n_steps.sum())}


def _filtered_iteration(pv, state, cfg, scenarios, lagged, vehicle, sonar, hold, g, model, fit_config) -> tuple:
    """Fly the current estimate and ``popsize`` perturbations of it; per world keep the best flight without a
    collision, and refit each network to the commands of the kept flights (what the controller saw, held)."""
    from fnn_torch.sim.vehicle import PLANES
    from fnn_torch.training.fit import FitConfig, fit
    from fnn_torch.training.pipeline import TRAIN_PLANES

    rng = np.random.default_rng(cfg.seed * 100_003 + g)
    theta = state["search"]["theta"]
    thetas = np.vstack([np.zeros(pv.n), theta, theta + cfg.sigma0 * rng.standard_normal((cfg.popsize, pv.n))])
    recorder = Recorder()
    scores, batch = fly(pv, thetas, scenarios, vehicle, sonar, hold, cfg.objective, seed=cfg.seed + g, lagged=lagged,
                        recorder=recorder)
    s = len(scenarios)
    collided = batch.metrics["collided"].reshape(len(thetas), s)
    cand = np.where(collided[1:], -np.inf, scores[1:])  # the estimate itself and its perturbations
    keep = 1 + np.argmax(cand, axis=0)  # (S,) member kept per world
    kept = (keep * s + np.arange(s))[np.isfinite(cand.max(axis=0))]
    sonar_in, target, speed, command, flight = recorder.samples(batch.n_steps, kept)
    plane = np.array([PLANES.index(sc.plane) for sc in scenarios])[flight % s]
    work = pv.model_with(model, theta)
    feats = work.features(*(torch.as_tensor(a, dtype=torch.float32) for a in (sonar_in, target, speed)))
    # Adam steps with the job's rates: a small move towards the kept flights (the hybrid rule's exact solve
    # for w would jump to a fit of a few flights)
    refit = dataclasses.replace(fit_config or FitConfig(), method="adam", epochs=cfg.refit_epochs, patience=None,
                                seed=cfg.seed + g)
    for name, (_, col) in NETWORKS.items():
        if name not in pv.networks:
            continue
        rows = np.isin(plane, [PLANES.index(p) for p in TRAIN_PLANES[name]])
        if rows.sum() >= 20:
            y = torch.as_tensor(command[rows, col], dtype=torch.float32)
            fit(work.nets[name], feats[name][rows], y, config=refit)
    state["search"]["theta"] = pv.encode(work)
    return scores, batch, cfg.sigma0


def search_vector(model: AUVController, cfg: ClosedLoopConfig, networks=None, reference=None) -> ParameterVector:
    """The vector the stage searches: ``model``'s parameters, pinned to ``reference``'s open-water commands
    (``cfg.exact_open_water``) and tied left-right and up-down (``cfg.mirror``, ``cfg.mirror_vertical``)."""
    pv = ParameterVector(model, cfg, *(() if networks is None else (networks,)))
    if cfg.exact_open_water:
        pv.pin_open_water(reference)
    if cfg.mirror:
        pv.tie_mirror("horizontal")
    if cfg.mirror_vertical:
        pv.tie_mirror("vertical")
    return pv


def flight_kind(name: str) -> str:
    """The kind of world a validation flight flies, from its name: ``held-out clutter 2`` and
    ``clutter_101+disturbed`` are ``clutter``, ``block_vertical_230_60_+12`` is ``block``."""
    name = name.removeprefix("held-out ").split("+disturbed")[0]
    return name.replace(" ", "_").split("_")[0]


def family_losses(kinds, outcomes, start, alpha: float = 0.05, collision_alpha: float = 0.0) -> list[str]:
    """The kinds in which an estimate's validation flights did worse than the start's on the same flights, each
    as "kind: what": more collisions (``collision_alpha`` 0: any; > 0: beyond the noise, a one-sided sign test
    over the kind's flights where exactly one of the two collided, at that level: at 0.25 two collisions more
    of two changed flights is a loss and one is not), or fewer goals beyond the noise (the same test over the
    flights where exactly one of the two reached the goal, at level ``alpha``). The stage judges with 0.25
    when validation flies every family (one collision more in one of twenty families is what chance gives a
    controller no worse than the start); its own rule, no more collisions than the start over all the
    validation flights, holds beside."""
    from fnn_torch.stats import sign_test_worse

    kinds = np.asarray(kinds)
    hit, got = np.asarray(outcomes["collided"], bool), np.asarray(outcomes["reached"], bool)
    hit0, got0 = np.asarray(start["collided"], bool), np.asarray(start["reached"], bool)
    worse = []
    for kind in dict.fromkeys(kinds.tolist()):
        k = kinds == kind
        if (sign_test_worse(hit[k], hit0[k]) <= collision_alpha if collision_alpha else hit[k].sum() > hit0[k].sum()):
            worse.append(f"{kind}: {int(hit[k].sum())} collisions against {int(hit0[k].sum())}")
        elif sign_test_worse(~got[k], ~got0[k]) < alpha:
            worse.append(f"{kind}: {int(got[k].sum())} goals against {int(got0[k].sum())}")
    return worse
