"""Simulator throughput: batched closed-loop vehicle-steps per second against a one-vehicle-at-a-time loop,
and against another commit of this repository, side by side in the same run.

    python -m fnn_torch.bench.sim [--vehicles 4096] [--steps 60] [--against REV] [--dynamics]

``--dynamics`` times the same clutter flights on the kinematic vehicle and on the 6-DOF REMUS 100
(``vehicle=remus100``), in turns.

``--against REV`` checks REV out in a temporary git worktree and times the same batched run there and
here in turns (each in a fresh interpreter), so a machine whose speed drifts moves both alike.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import clutter

#: the batched run, as a program that any version of the package with these names runs the same
_BATCHED = """
import json, sys, time
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import clutter
vehicles, steps, distinct = (int(a) for a in sys.argv[1:4])
worlds = [clutter(seed) for seed in range(distinct)]
scenarios = [worlds[i % distinct] for i in range(vehicles)]
run_episodes(scenarios[:8], PotentialField(), max_time_s=2, path_ratio=False)
best = 0.0
for _ in range(2):
    t0 = time.perf_counter()
    batch = run_episodes(scenarios, PotentialField(), max_time_s=steps, path_ratio=False)
    best = max(best, int(batch.n_steps.sum()) / (time.perf_counter() - t0))
print(json.dumps(best))
"""


def machine() -> str:
    """The machine a number was measured on: CPU, cores, memory and the versions that set the speed."""
    from importlib.metadata import PackageNotFoundError, version

    cpu, mem = platform.processor() or platform.machine(), ""
    try:
        info = Path("/proc/cpuinfo").read_text()
        model = next((line.split(":", 1)[1].strip() for line in info.splitlines() if line.startswith("model name")),
                     None)
        cpu = f"{platform.machine()} {model}" if model else cpu
        kib = next(int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines()
                   if line.startswith("MemTotal"))
        mem = f", {kib / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    libs = []
    for lib in ("numpy", "onnxruntime", "torch"):
        try:
            libs.append(f"{lib} {version(lib)}")
        except PackageNotFoundError:
            continue
    return ", ".join([f"{cpu}, {os.cpu_count()} cores{mem}", f"Python {platform.python_version()}", *libs])


def _rate(scenarios, steps: int, repeats: int = 1) -> tuple[float, int]:
    """Best vehicle-steps per second over ``repeats`` runs; counts only periods a vehicle actually flew.
    The path-ratio metric's grid planner is left out: it is a metric, not the simulator."""
    best, flown = 0.0, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        batch = run_episodes(scenarios, PotentialField(), max_time_s=steps, path_ratio=False)
        dt = time.perf_counter() - t0
        flown = int(batch.n_steps.sum())
        best = max(best, flown / dt)
    return best, flown


def bench_sim(vehicles: int = 4096, steps: int = 60, distinct: int = 64, loop_vehicles: int = 16) -> dict:
    """Batched rate over ``vehicles`` (``distinct`` seeded clutter worlds, 10 obstacles each) vs a loop."""
    worlds = [clutter(seed) for seed in range(distinct)]
    scenarios = [worlds[i % distinct] for i in range(vehicles)]
    run_episodes(scenarios[:8], PotentialField(), max_time_s=2, path_ratio=False)  # warm-up (imports, caches)
    batched, flown = _rate(scenarios, steps, repeats=2)
    t0 = time.perf_counter()
    looped_steps = 0
    for s in scenarios[:loop_vehicles]:
        looped_steps += int(run_episodes([s], PotentialField(), max_time_s=steps, path_ratio=False).n_steps.sum())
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


def bench_dynamics(vehicles: int = 512, steps: int = 60, distinct: int = 64, rounds: int = 2) -> dict:
    """Batched vehicle-steps/s of the kinematic vehicle and of the REMUS 100 (its limits measured from the model)
    over the same clutter flights, ``rounds`` turns each, the best turn reported."""
    from fnn_torch.hull import Remus100
    from fnn_torch.sim.remus import measured_limits
    from fnn_torch.sim.vehicle import VehicleParams

    worlds = [clutter(seed) for seed in range(distinct)]
    scenarios = [worlds[i % distinct] for i in range(vehicles)]
    kinds = {"kinematic": VehicleParams(), "remus100": measured_limits(Remus100(), VehicleParams(length_m=1.33))}
    run_episodes(scenarios[:8], PotentialField(), max_time_s=2, path_ratio=False)
    best = dict.fromkeys(kinds, 0.0)
    for _ in range(rounds):
        for name, vehicle in kinds.items():
            t0 = time.perf_counter()
            batch = run_episodes(scenarios, PotentialField(vehicle), vehicle, max_time_s=steps, path_ratio=False)
            best[name] = max(best[name], int(batch.n_steps.sum()) / (time.perf_counter() - t0))
    sub = Remus100().substep_s
    return {"machine": machine(), "vehicles": vehicles, "steps": steps, "substep_s": sub,
            "kinematic_vehicle_steps_per_s": best["kinematic"], "remus100_vehicle_steps_per_s": best["remus100"],
            "ratio": best["kinematic"] / best["remus100"]}


def _run_batched(root: Path, vehicles: int, steps: int, distinct: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run([sys.executable, "-c", _BATCHED, str(vehicles), str(steps), str(distinct)], env=env,
                         cwd=root, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"the batched run in {root} failed:\n{out.stderr[-2000:]}")
    return float(json.loads(out.stdout.strip().splitlines()[-1]))


def bench_against(rev: str, vehicles: int = 4096, steps: int = 60, distinct: int = 64, rounds: int = 4) -> dict:
    """Batched vehicle-steps/s of this checkout and of commit ``rev``: ``rounds`` turns of each, the best of two
    runs per turn, the best turn reported."""
    here = Path(__file__).resolve().parents[2]
    top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=here, capture_output=True, text=True)
    if top.returncode != 0:
        raise RuntimeError(f"--against needs a git checkout of fnn_torch; {here} is not one")
    with tempfile.TemporaryDirectory(prefix="fnn_against_") as tmp:
        old = Path(tmp) / "rev"
        add = subprocess.run(["git", "worktree", "add", "--detach", str(old), rev], cwd=here, capture_output=True,
                             text=True)
        if add.returncode != 0:
            raise RuntimeError(f"cannot check out {rev!r}: {add.stderr.strip()}")
        try:
            best = {"this": 0.0, rev: 0.0}
            for _ in range(rounds):
                for key, root in (("this", here), (rev, old)):
                    best[key] = max(best[key], _run_batched(root, vehicles, steps, distinct))
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=here, capture_output=True)
    return {"machine": machine(), "vehicles": vehicles, "steps": steps, "rev": rev,
            "this_vehicle_steps_per_s": best["this"], "rev_vehicle_steps_per_s": best[rev],
            "ratio": best["this"] / best[rev]}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--against", metavar="REV", help="also time commit REV's simulator, in turns with this one")
    ap.add_argument("--dynamics", action="store_true", help="also time the REMUS 100 against the kinematic vehicle")
    args = ap.parse_args(argv)
    r = bench_sim(args.vehicles, args.steps)
    print(f"machine: {r['machine']}")
    print(f"batched ({r['vehicles']} vehicles, {r['obstacles_per_world']} obstacles each): "
          f"{r['batched_vehicle_steps_per_s']:,.0f} vehicle-steps/s")
    print(f"one vehicle at a time:                      {r['loop_vehicle_steps_per_s']:,.0f} vehicle-steps/s")
    print(f"ratio: {r['ratio']:.0f}x (target >= 50x, and >= 300k vehicle-steps/s)")
    if args.against:
        a = bench_against(args.against, args.vehicles, args.steps)
        r["against"] = a
        print(f"this checkout {a['this_vehicle_steps_per_s']:,.0f} vehicle-steps/s, {a['rev']} "
              f"{a['rev_vehicle_steps_per_s']:,.0f}: ratio {a['ratio']:.2f} (target >= 2)")
    if args.dynamics:
        d = bench_dynamics()
        r["dynamics"] = d
        print(f"{d['vehicles']} vehicles: kinematic {d['kinematic_vehicle_steps_per_s']:,.0f} vehicle-steps/s, "
              f"remus100 ({d['substep_s']:g} s RK4 sub-steps) {d['remus100_vehicle_steps_per_s']:,.0f}: "
              f"kinematic / remus100 = {d['ratio']:.1f}")
    return r


if __name__ == "__main__":
    main()
