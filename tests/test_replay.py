"""Hard-world replay (``training.closed_loop.replay``): which failed worlds are kept, which are flown again,
and a stage that replays them resuming to the same result."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from fnn_torch.models.auv import AUVNetConfig
from fnn_torch.sim.scenarios import validation_set
from fnn_torch.sim.sonar import SonarConfig
from fnn_torch.sim.vehicle import VehicleParams
from fnn_torch.training.checkpoint import build_model, model_spec
from fnn_torch.training.closed_loop import STATE, ClosedLoopConfig, fly, train_closed_loop, training_flights
from fnn_torch.training.closed_loop import state as saved_state
from fnn_torch.training.closed_loop.replay import BUFFER_PER_SLOT, pick, update

RULES = yaml.safe_load((Path(__file__).parents[1] / "configs/rule_base/expert.yaml").read_text())


def entry(name, hardness, born, flown=0):
    return {"scenario": name, "lagged": False, "hardness": hardness, "flown": flown, "born": born}


def test_the_hardest_worlds_are_picked_first_and_the_newest_on_a_tie():
    buffer = [entry("a", 0.2, 1), entry("b", 0.5, 1), entry("c", 0.2, 3), entry("d", 1.0, 0)]
    assert [e["scenario"] for e in pick(buffer, 3)] == ["d", "b", "c"]
    assert [e["scenario"] for e in pick(buffer, 9)] == ["d", "b", "c", "a"]
    assert pick(buffer, 0) == [] and pick([], 4) == []


def test_a_fresh_world_joins_only_when_a_flight_of_the_search_failed_in_it():
    # two members (rows), three fresh worlds: none, one and both members failed
    failed = np.array([[False, True, True], [False, False, True]])
    out = update([], [], ["x", "y", "z"], [False, True, False], failed, generation=7, k=2, times=3)
    assert [(e["scenario"], e["hardness"], e["lagged"], e["born"], e["flown"]) for e in out] == [
        ("z", 1.0, False, 7, 0), ("y", 0.5, True, 7, 0)]


def test_a_replayed_world_stays_while_it_is_failed_and_flown_fewer_than_times_times():
    solved, failing, worn = entry("solved", 1.0, 0), entry("failing", 1.0, 1), entry("worn", 1.0, 2, flown=2)
    waiting = entry("waiting", 0.1, 0)
    buffer = [solved, failing, worn, waiting]
    failed = np.array([[False, False, True, True]])  # one fresh world, then the three picked
    out = update(buffer, [solved, failing, worn], ["fresh"], [False], failed, generation=5, k=3, times=3)
    names = {e["scenario"]: e for e in out}
    assert set(names) == {"failing", "waiting"}  # solved: no failed flight; worn: its third replay
    assert names["failing"]["flown"] == 1 and names["failing"]["born"] == 1
    assert names["failing"]["hardness"] == 1.0 and failing["flown"] == 0  # the new share; the old entry untouched
    out = update(out, [names["failing"]], [], [], np.array([[True], [False]]), generation=6, k=3, times=3)
    assert [(e["scenario"], e["hardness"], e["flown"]) for e in out] == [("failing", 0.5, 2), ("waiting", 0.1, 0)]
    assert names["waiting"] is waiting  # not flown this generation: untouched


def test_the_buffer_keeps_the_hardest_up_to_its_size():
    k = 1
    fresh = [f"w{i}" for i in range(BUFFER_PER_SLOT + 3)]
    failed = np.zeros((4, len(fresh)), dtype=bool)
    for i in range(len(fresh)):
        failed[: 1 + i % 4, i] = True  # hardness 0.25, 0.5, 0.75, 1, 0.25, ...
    out = update([], [], fresh, [False] * len(fresh), failed, generation=0, k=k, times=3)
    # 7 worlds of hardness 0.25, 0.5, 0.75, 1, 0.25, 0.5, 0.75: the 4 kept are the hardest
    assert sorted(e["hardness"] for e in out) == [0.5, 0.75, 0.75, 1.0] == sorted(failed.mean(axis=0))[-4:]


def test_update_refuses_a_failure_table_of_other_flights():
    with pytest.raises(ValueError, match=r"failed must be \(members, 2\)"):
        update([], [], ["a", "b"], [False, False], np.zeros((3, 3), dtype=bool), 0, 1, 3)


class _Batch:
    """What ``_failed`` and ``_row`` read of an ``EpisodeBatch``: member-major metrics and steps."""

    def __init__(self, reached, collided):
        self.metrics = {"reached": np.ravel(reached), "collided": np.ravel(collided)}
        self.n_steps = np.full(np.size(reached), 10)


def test_a_collision_always_fails_and_a_miss_only_where_the_start_reached_the_goal():
    from fnn_torch.training.closed_loop.stage import _failed

    # members: the start, the estimate, one candidate; worlds: start reached (estimate misses without a
    # collision), start collided (the candidate collides too), start timed out (the estimate times out too)
    reached = np.array([[1, 0, 0], [0, 0, 0], [1, 1, 1]], dtype=bool)
    collided = np.array([[0, 1, 0], [0, 0, 0], [0, 1, 0]], dtype=bool)
    assert _failed(_Batch(reached, collided), 3).tolist() == [[True, False, False], [False, True, False]]


def test_the_curve_of_a_generation_is_over_its_fresh_worlds_only():
    from fnn_torch.training.closed_loop.stage import _row

    scores = np.array([[1.0, 0.0, -9.0], [0.5, 0.5, -9.0], [0.0, 1.0, -9.0], [1.0, 1.0, -9.0]])  # 2 fresh, 1 replayed
    collided = np.array([[0, 1, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1]], dtype=bool)
    row = _row(scores, _Batch(~collided, collided), 2, 0.3)
    curve = (row["train_start"], row["train_estimate"], row["train_best"], row["train_population"])
    assert curve == (0.5, 0.5, 1.0, 0.75)
    assert (row["collision_start"], row["collision_estimate"]) == (0.5, 0.0)
    assert row["vehicle_steps"] == 120 and row["step_size"] == 0.3  # every flight's steps, replayed ones too


def test_bad_replay_settings_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="replay_per_generation"):
        ClosedLoopConfig(replay_per_generation=-1)
    with pytest.raises(ValueError, match="replay_times"):
        ClosedLoopConfig(replay_times=0)


# ---- in the stage ------------------------------------------------------------------------------------------

V, S = VehicleParams(), SonarConfig()
REPLAY = ClosedLoopConfig(generations=4, popsize=6, worlds_per_kind=1, clutter_per_generation=1,
                          passages_per_generation=0, climbs_per_generation=0, val_every=2, episode_time_s=140.0,
                          replay_per_generation=2)


def expert():
    return build_model(model_spec(V, S, AUVNetConfig(), RULES))


@pytest.fixture(scope="module")
def replayed_run(tmp_path_factory):
    from fnn_torch.training.closed_loop import stage

    out = tmp_path_factory.mktemp("replay")
    model = expert()
    flown = []  # the worlds of each generation's batch, as the stage flew them

    def recording(pv, thetas, scenarios, *args, **kwargs):
        flown.append((list(scenarios), np.asarray(kwargs["lagged"])))
        return fly(pv, thetas, scenarios, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(stage, "fly", recording)
        result = train_closed_loop(model, REPLAY, V, S, 2, validation_set(clutter_seeds=1), out, log=lambda *_: None)
    return model, result, out, flown


def test_the_stage_flies_earlier_worlds_again_and_only_those(replayed_run):
    """Every generation flies its own fresh worlds and then up to two replayed ones, each a fresh world of an
    earlier generation (the same obstacles, faults and latency), none twice; the buffer holds such worlds."""
    _, result, out, flown = replayed_run
    replayed = [r["replayed"] for r in result["history"]]
    assert replayed[0] == 0 and all(0 <= n <= 2 for n in replayed) and sum(replayed) > 0  # seed 0: 0, 1, 1, 2
    assert len(flown) == REPLAY.generations
    for g, (scenarios, lagged) in enumerate(flown):
        fresh, fresh_lagged = training_flights(REPLAY, g)
        assert scenarios[:len(fresh)] == fresh and lagged[:len(fresh)].tolist() == fresh_lagged.tolist()
        tail = list(zip(scenarios[len(fresh):], lagged[len(fresh):], strict=True))
        assert len(tail) == replayed[g]
        earlier = [(s, bool(lag)) for h in range(g) for s, lag in zip(*training_flights(REPLAY, h), strict=True)]
        assert all((s, bool(lag)) in earlier for s, lag in tail) and len({id(s) for s, _ in tail}) == len(tail)
    state = saved_state.load(out, world=lambda born, index: training_flights(REPLAY, born)[0][index])
    assert state["replay"]
    for e in state["replay"]:  # each saved entry names a fresh world of an earlier generation, lag included
        fresh, lagged = training_flights(REPLAY, e["born"])
        assert e["scenario"] == fresh[e["index"]] and bool(lagged[e["index"]]) == e["lagged"]
        assert e["born"] < REPLAY.generations
        assert 0 < e["hardness"] <= 1 and 0 <= e["flown"] < REPLAY.replay_times


def test_a_stage_with_replay_resumes_to_the_same_result(replayed_run, tmp_path):
    model, result, _, _ = replayed_run
    train_closed_loop(expert(), dataclasses.replace(REPLAY, generations=2), V, S, 2, validation_set(clutter_seeds=1),
                      tmp_path, log=lambda *_: None)
    resumed = expert()
    again = train_closed_loop(resumed, REPLAY, V, S, 2, validation_set(clutter_seeds=1), tmp_path,
                              log=lambda *_: None)

    def untimed(rows):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]

    assert untimed(again["history"]) == untimed(result["history"]) and again["validation"] == result["validation"]
    for (name, a), b in zip(model.state_dict().items(), resumed.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_a_pickled_state_in_a_run_folder_is_refused_and_never_loaded(tmp_path):
    """A ``closed_loop.pkl`` (an older version's state, or a hostile file that would run code when unpickled)
    stops the stage with the reason before any flight, and its code never runs."""
    import os
    import pickle

    ran = tmp_path / "ran"

    class Hostile:
        def __reduce__(self):
            return (os.system, (f"touch {ran}",))

    (tmp_path / "closed_loop.pkl").write_bytes(pickle.dumps({"format": "fnn_torch.closed_loop/1", "x": Hostile()}))
    with pytest.raises(ValueError, match=r"closed_loop\.pkl .* stored as a pickle; it is never loaded"):
        train_closed_loop(expert(), REPLAY, V, S, 2, validation_set(clutter_seeds=1), tmp_path, log=lambda *_: None)
    assert not ran.exists() and not (tmp_path / STATE).exists()


def test_a_truncated_state_is_refused_with_its_name(replayed_run, tmp_path):
    import shutil

    _, _, out, _ = replayed_run
    shutil.copy(out / STATE, tmp_path / STATE)
    (tmp_path / STATE).write_bytes((tmp_path / STATE).read_bytes()[:-10])
    with pytest.raises(ValueError, match=r"closed_loop\.npz is corrupt"):
        train_closed_loop(expert(), REPLAY, V, S, 2, validation_set(clutter_seeds=1), tmp_path, log=lambda *_: None)
