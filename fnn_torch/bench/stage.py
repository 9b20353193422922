"""The closed-loop stage's flying speed against the bare simulator flying the same batch.

    python -m fnn_torch.bench.stage [--generations 2] [--popsize 16]

Generations of the default stage (``python train.py``'s closed-loop settings) as it flies: a population of
perturbed expert controllers in each generation's fresh worlds (the numpy graph behind the sonar hold, the
common fault draws and the lag). The same batch is then flown again by a fixed controller that replays the
commands the stage issued, step by step: the same trajectories, the same sensing, no controller math.
Vehicle-steps per second of each, best of ``--rounds`` in turns, and their ratio (the target: the stage at
least half the bare simulator's rate).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from fnn_torch.sim.episode import PassesAltitude


class Replay(PassesAltitude):
    """The fixed controller: the commands (T, N, 3) of a flown batch (``EpisodeBatch.command``), one per step,
    whatever it is given."""

    def __init__(self, commands) -> None:
        self.commands, self.t = commands, 0

    def reset(self, ctx=None) -> None:
        self.t = 0

    def __call__(self, sonar, target_angle, speed, *altitude, **velocity) -> np.ndarray:
        self.t += 1
        return self.commands[self.t - 1]


def bench_stage(popsize: int = 16, generations: int = 2, rounds: int = 2, seed: int = 0) -> dict:
    from fnn_torch.bench.leave_out import default_job
    from fnn_torch.sim.episode import run_episodes
    from fnn_torch.training.checkpoint import build_model, model_spec
    from fnn_torch.training.closed_loop import training_flights
    from fnn_torch.training.closed_loop.flights import stage_stack
    from fnn_torch.training.closed_loop.stage import search_vector

    job = default_job()  # python train.py's vehicle, sonar, networks, rules and closed-loop settings
    vehicle, sonar = job.vehicle, job.sonar
    cfg = dataclasses.replace(job.closed_loop, popsize=popsize, seed=seed)
    pv = search_vector(build_model(model_spec(vehicle, sonar, job.net, job.rule_base)), cfg)
    rng = np.random.default_rng(seed)
    stage_s = replay_s = 0.0
    steps = 0
    for g in range(generations):
        flights, lagged = training_flights(cfg, g)
        thetas = rng.normal(0.0, cfg.sigma0, (popsize, pv.n))
        best = [np.inf, np.inf]
        for _ in range(rounds):
            graph = pv.controller(thetas, np.repeat(np.arange(popsize), len(flights)))
            ctrl, batch_flights, clean = stage_stack(graph, popsize, flights, vehicle, sonar, 2, seed, lagged)
            t0 = time.perf_counter()
            batch = run_episodes(batch_flights, ctrl, vehicle, clean, seed=seed, path_ratio=False)
            best[0] = min(best[0], time.perf_counter() - t0)
            t0 = time.perf_counter()
            again = run_episodes(batch_flights, Replay(batch.command), vehicle, clean, seed=seed, path_ratio=False)
            best[1] = min(best[1], time.perf_counter() - t0)
            if not np.array_equal(again.n_steps, batch.n_steps):
                raise RuntimeError("bench.stage: the replayed flights ended elsewhere than the stage's")
        steps += int(batch.n_steps.sum())
        stage_s, replay_s = stage_s + best[0], replay_s + best[1]
    return {"popsize": popsize, "generations": generations, "vehicles": popsize * len(flights),
            "vehicle_steps": steps, "stage_vehicle_steps_per_s": steps / stage_s,
            "bare_vehicle_steps_per_s": steps / replay_s, "ratio": replay_s / stage_s}


def main(argv=None) -> dict:
    from fnn_torch.bench.sim import machine

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--generations", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    r = bench_stage(args.popsize, args.generations, args.rounds)
    print(f"machine: {machine()}")
    print(f"stage: {r['vehicles']} vehicles, {r['vehicle_steps']:,} vehicle-steps: "
          f"{r['stage_vehicle_steps_per_s']:,.0f}/s; the same flights replayed by a fixed controller: "
          f"{r['bare_vehicle_steps_per_s']:,.0f}/s; ratio {r['ratio']:.2f} (target >= 0.5)")
    return r


if __name__ == "__main__":
    main()
