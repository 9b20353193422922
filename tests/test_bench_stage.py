"""``bench.stage``: the stage's flights and the bare simulator's replay of them are the same flights."""

import numpy as np
import pytest

from fnn_torch.bench.stage import Replay
from fnn_torch.sim.controllers import PotentialField
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import clutter


def test_a_replay_of_the_recorded_commands_flies_the_same_trajectories():
    worlds = [clutter(s) for s in range(3)]
    flown = run_episodes(worlds, PotentialField(), seed=3, path_ratio=False)
    again = run_episodes(worlds, Replay(flown.command), seed=3, path_ratio=False)
    assert np.array_equal(flown.n_steps, again.n_steps) and flown.n_steps.min() > 10
    np.testing.assert_array_equal(flown.pos, again.pos)


def test_the_stage_bench_counts_the_flights_it_times():
    from fnn_torch.bench.stage import bench_stage

    r = bench_stage(popsize=2, generations=1, rounds=1)
    assert r["vehicles"] == 2 * 21 and r["vehicle_steps"] > r["vehicles"] * 50  # the default's 21 worlds
    assert r["ratio"] > 0
    assert r["ratio"] == pytest.approx(r["stage_vehicle_steps_per_s"] / r["bare_vehicle_steps_per_s"])
