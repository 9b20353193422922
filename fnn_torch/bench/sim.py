"""Simulator throughput: batched closed-loop vehicle-steps per second against a one-vehicle-at-a-time loop.

    python -m fnn_torch.bench.sim [--vehicles 4096] [--steps 60]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import clutter


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def _rate(scenarios, steps: int, repeats: int = 1) -> tuple[float, int]:
    """Best vehicle-steps per second over ``repeats`` runs; counts only periods a vehicle actually flew."""
    best, flown = 0.0, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        batch = run_episodes(scenarios, PotentialField(), max_time_s=steps)
        dt = time.perf_counter() - t0
        flown = int(batch.n_steps.sum())
        best = max(best, flown / dt)
    return best, flown


def bench_sim(vehicles: int = 4096, steps: int = 60, distinct: int = 64, loop_vehicles: int = 16) -> dict:
    """Batched rate over ``vehicles`` (``distinct`` seeded clutter worlds, 10 obstacles each) vs a loop."""
    worlds = [clutter(seed) for seed in range(distinct)]
    scenarios = [worlds[i % distinct] for i in range(vehicles)]
    run_episodes(scenarios[:8], PotentialField(), max_time_s=2)  # warm-up (imports, caches)
    batched, flown = _rate(scenarios, steps, repeats=2)
    t0 = time.perf_counter()
    looped_steps = 0
    for s in scenarios[:loop_vehicles]:
        looped_steps += int(run_episodes([s], PotentialField(), max_time_s=steps).n_steps.sum())
    looped = looped_steps / (time.perf_counter() - t0)
    return {
        "machine": machine(),
        "vehicles": vehicles,
        "obstacles_per_world": 10,
        "steps": steps,
        "batched_vehicle_steps_per_s": batched,
        "loop_vehicle_steps_per_s": looped,
        "ratio": batched / looped,
        "vehicle_steps_flown": flown,
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=60)
    args = ap.parse_args(argv)
    r = bench_sim(args.vehicles, args.steps)
    print(f"machine: {r['machine']}")
    print(f"batched ({r['vehicles']} vehicles, {r['obstacles_per_world']} obstacles each): "
          f"{r['batched_vehicle_steps_per_s']:,.0f} vehicle-steps/s")
    print(f"one vehicle at a time:                      {r['loop_vehicle_steps_per_s']:,.0f} vehicle-steps/s")
    print(f"ratio: {r['ratio']:.0f}x (target >= 50x, and >= 300k vehicle-steps/s)")
    return r


if __name__ == "__main__":
    main()
