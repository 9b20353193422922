"""Hard-world replay (``training.closed_loop.replay``): which failed worlds are kept, which are flown again,
and a stage that replays them resuming to the same result."""

import dataclasses
import pickle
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
from fnn_torch.training.closed_loop import STATE, ClosedLoopConfig, train_closed_loop, training_flights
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
    assert names["waiting"] is waiting  # not flown this generation: untouched


def test_the_buffer_keeps_the_hardest_up_to_its_size():
    k = 1
    fresh = [f"w{i}" for i in range(BUFFER_PER_SLOT + 3)]
    failed = np.zeros((4, len(fresh)), dtype=bool)
    for i in range(len(fresh)):
        failed[: 1 + i % 4, i] = True  # hardness 0.25, 0.5, 0.75, 1, 0.25, ...
    out = update([], [], fresh, [False] * len(fresh), failed, generation=0, k=k, times=3)
    assert len(out) == BUFFER_PER_SLOT * k
    assert min(e["hardness"] for e in out) >= max(h for h in failed.mean(axis=0)
                                                  if h not in [e["hardness"] for e in out])


def test_update_refuses_a_failure_table_of_other_flights():
    with pytest.raises(ValueError, match=r"failed must be \(members, 2\)"):
        update([], [], ["a", "b"], [False, False], np.zeros((3, 3), dtype=bool), 0, 1, 3)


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
    out = tmp_path_factory.mktemp("replay")
    model = expert()
    result = train_closed_loop(model, REPLAY, V, S, 2, validation_set(clutter_seeds=1), out, log=lambda *_: None)
    return model, result, out


def test_the_stage_flies_earlier_worlds_again_and_only_those(replayed_run):
    """Every generation after the first flies up to two replayed worlds, each one a world of an earlier
    generation's fresh flights (the same obstacles, current and latency); the buffer holds worlds only."""
    _, result, out = replayed_run
    replayed = [r["replayed"] for r in result["history"]]
    assert replayed[0] == 0 and all(0 <= n <= 2 for n in replayed) and sum(replayed) > 0  # seed 0: 0, 1, 1, 2
    state = pickle.loads((out / STATE).read_bytes())
    for e in state["replay"]:
        fresh, lagged = training_flights(REPLAY, e["born"])
        same = [i for i, s in enumerate(fresh) if s == e["scenario"]]
        assert same and bool(lagged[same[0]]) == e["lagged"], e["scenario"].name
        assert 0 < e["hardness"] <= 1 and 0 <= e["flown"] < REPLAY.replay_times


def test_a_stage_with_replay_resumes_to_the_same_result(replayed_run, tmp_path):
    model, result, _ = replayed_run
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
