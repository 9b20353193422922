"""The main job in-process: training beats the expert rules, artifacts on disk, checkpoints, determinism, subsets."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from fnn_torch.data import Dataset, TypicalConfig
from fnn_torch.models.auv import NETWORKS, TorchController
from fnn_torch.progress import Stepped, bar, max_periods
from fnn_torch.sim.episode import run_episodes
from fnn_torch.sim.scenarios import make_scenarios, open_water, validation_set
from fnn_torch.sim.vehicle import PLANES
from fnn_torch.training.checkpoint import build_model, load_checkpoint, model_spec
from fnn_torch.training.closed_loop import ClosedLoopConfig
from fnn_torch.training.fit import FitConfig, loss_fn
from fnn_torch.training.pipeline import TRAIN_PLANES, TrainJob, run, split_by_episode

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
EPOCHS = 30
# The test's own rates (not a tuned default): large enough that 30 epochs on the tiny data move every network.
OPTIM = FitConfig(method="adam", lr_w=0.3, lr_c=0.02, lr_sigma=0.02, epochs=EPOCHS, batch_size=64, patience=None)
# Measured with seeds 0-2 on the tiny data: trained / expert validation loss 0.47-0.72 (heading), 0.60-0.89
# (pitch, fewest samples), 0.19-0.47 (speed); seed 0 gives 0.47 / 0.62 / 0.47.
RATIO = 0.8


def tiny_data() -> TypicalConfig:
    d = yaml.safe_load((CONFIGS / "data" / "tiny.yaml").read_text())
    for k in ("dagger_rounds", "val_fraction", "root"):
        d.pop(k)
    return TypicalConfig(**{**d, "kinds": tuple(d["kinds"])})


@pytest.fixture(scope="module")
def base_job(tmp_path_factory) -> TrainJob:
    return TrainJob(
        rule_base=yaml.safe_load((CONFIGS / "rule_base" / "expert.yaml").read_text()), optim=OPTIM,
        data=tiny_data(), dagger_rounds=0, select_closed_loop=False, val_fraction=0.25, seed=0, plots=True,
        eval_scenarios=tuple(make_scenarios("paper_horizontal")),
        data_root=str(tmp_path_factory.mktemp("data")),
        closed_loop=ClosedLoopConfig(generations=2, popsize=4, worlds_per_kind=1, clutter_per_generation=1,
                                     passages_per_generation=0, climbs_per_generation=0,
                                     val_every=2, val_draws=1, val_worlds_per_kind=1))


@pytest.fixture(scope="module")
def trained(base_job, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    result = run(base_job, out, log=lambda *_: None)
    return result, out


def read_csv(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def val_losses(model, job: TrainJob, ds: Dataset) -> dict[str, float]:
    """E (eq. 9) of each network on the job's validation split, computed here from the data on disk."""
    _, val = split_by_episode(ds, job.val_fraction, job.seed)
    f = model.features(*(torch.as_tensor(a, dtype=torch.float32) for a in (ds.sonar, ds.target_angle, ds.speed)))
    out = {}
    for name, (_, col) in NETWORKS.items():
        va = val & np.isin(ds.plane, [PLANES.index(p) for p in TRAIN_PLANES[name]])
        with torch.no_grad():
            pred = model.nets[name](f[name][va])
        out[name] = float(loss_fn(pred, torch.as_tensor(ds.command[va, col], dtype=torch.float32)[:, None]))
    return out


def dataset_of(out: Path) -> Dataset:
    return Dataset.load(Path(json.loads((out / "fit.json").read_text())["data"]) / "samples.npz")


def test_training_beats_the_expert_rules(trained):
    result, _ = trained
    for name in NETWORKS:
        f = result["fit"][name]
        assert f["val_loss"] < RATIO * f["expert_val_loss"], name
        assert f["epochs"] == EPOCHS
    ratios = [result["fit"][n]["val_loss"] / result["fit"][n]["expert_val_loss"] for n in NETWORKS]
    assert result["imitation_loss_ratio"] == pytest.approx(float(np.mean(ratios)), rel=1e-12)
    assert result["imitation_loss_ratio"] < RATIO
    # the sweep objective is flight: the shipped controller's closed-loop score on the validation set
    assert result["objective"] == result["validation"]["score"]
    n = len(validation_set()) + 9  # the validation set + 1 held-out world of each of the 9 training kinds, 1 draw
    assert result["validation"]["flights"] == n


def test_result_json_is_the_returned_result(trained):
    result, out = trained
    on_disk = json.loads((out / "result.json").read_text())
    assert on_disk["objective"] == pytest.approx(result["objective"], rel=1e-12)
    assert on_disk["fit"] == result["fit"]
    assert on_disk["samples"] == result["samples"] == len(dataset_of(out))
    assert {"trained", "expert"} <= set(result["eval"])


def test_checkpoints_reproduce_the_reported_losses(trained, base_job):
    """expert.pt and imitation.pt load with weights_only=True and give the val losses the job reported;
    model.pt is what ships, after the closed-loop stage."""
    result, out = trained
    ds = dataset_of(out)
    expert, payload = load_checkpoint(out / "expert.pt")
    model, model_payload = load_checkpoint(out / "imitation.pt")
    assert payload["extra"] == {"kind": "expert"} and model_payload["extra"]["kind"] == "imitation"
    assert load_checkpoint(out / "model.pt")[1]["extra"]["kind"] == "trained"
    got_expert, got_model = val_losses(expert, base_job, ds), val_losses(model, base_job, ds)
    for name in NETWORKS:
        assert got_expert[name] == pytest.approx(result["fit"][name]["expert_val_loss"], rel=1e-5)
        assert got_model[name] == pytest.approx(result["fit"][name]["val_loss"], rel=1e-5)


def test_expert_checkpoint_is_the_untrained_expert(trained, base_job):
    _, out = trained
    expert, payload = load_checkpoint(out / "expert.pt")
    fresh = build_model(model_spec(base_job.vehicle, base_job.sonar, base_job.net, base_job.rule_base))
    assert payload["spec"] == model_spec(base_job.vehicle, base_job.sonar, base_job.net, base_job.rule_base)
    for k, v in fresh.state_dict().items():
        assert torch.equal(v, expert.state_dict()[k]), k
    trained_model, _ = load_checkpoint(out / "model.pt")
    assert not torch.equal(trained_model.nets["heading"].w, expert.nets["heading"].w)  # training moved it


def test_reported_flights_are_the_checkpoints(trained, base_job):
    """result.json's closed-loop metrics come from the exported graphs of exactly these checkpoints.

    The job flies the ONNX export; it agrees with the reloaded checkpoint to float precision on every sample
    (closed loops amplify 1e-6 differences near obstacles, so torch flights are not compared metric by metric),
    and flying the same graph again, behind the job's SonarHold and TrapEscape, reproduces the reported metrics
    exactly.
    """
    from fnn_torch.runtime import OnnxController
    from fnn_torch.training.pipeline import evaluated

    result, out = trained
    ds = dataset_of(out)
    for kind, ckpt, graph in (("trained", "model.pt", "controller.onnx"), ("expert", "expert.pt", "expert.onnx")):
        model, _ = load_checkpoint(out / ckpt)
        onnx = OnnxController.load(out / graph)
        # the samples carry no altimeter reading: a random one around the floor, so the floor is compared too
        altitude = np.random.default_rng(0).uniform(0.0, 10.0, (len(ds.speed), 1))
        torch_cmd = TorchController(model)(ds.sonar, ds.target_angle, ds.speed, altitude)
        bare = onnx.with_escape(False)  # a new mission's first period, the escape off: the hold holds nothing yet,
        # and the escape's turn off a side echo in the way (a stopped vehicle's first period) is not the networks'
        assert bare(ds.sonar, ds.target_angle, ds.speed, altitude) == pytest.approx(torch_cmd, abs=1e-4), kind
        summary = run_episodes(list(base_job.eval_scenarios), evaluated(base_job, onnx), base_job.vehicle,
                               base_job.sonar, seed=base_job.seed).summary()
        want = result["eval"][kind]
        assert summary.keys() == want.keys()
        for k, v in summary.items():
            assert (math.isnan(v) and math.isnan(want[k])) or v == want[k], (kind, k)


def test_metrics_csv_one_row_per_epoch_per_network(trained):
    result, out = trained
    rows = read_csv(out / "metrics.csv")
    assert list(rows[0]) == ["round", "network", "epoch", "train_loss", "val_loss", "lr_w", "lr_c", "lr_sigma",
                             "seconds"]
    assert len(rows) == EPOCHS * len(NETWORKS)
    for name in NETWORKS:
        mine = [r for r in rows if r["network"] == name]
        assert [int(r["epoch"]) for r in mine] == list(range(1, EPOCHS + 1))
        assert {r["round"] for r in mine} == {"0"}
        assert float(mine[0]["lr_w"]) == pytest.approx(OPTIM.lr_w)
        # the kept model is the best epoch (patience None: all epochs run, best restored)
        assert min(float(r["val_loss"]) for r in mine) == pytest.approx(result["fit"][name]["val_loss"], rel=1e-5)


def test_figures_are_drawn(trained, drawn):
    _, out = trained
    figures = ["learning_curves.png", *(f"mf_{n}.png" for n in NETWORKS)]
    figures += [str(p.relative_to(out)) for p in (out / "eval").glob("*.png")]
    assert len(figures) > 4  # the evaluation draws trajectories too
    for name in figures:
        drawn(out / name)
    assert (out / "eval" / "metrics.json").is_file() and (out / "eval" / "table.md").is_file()


def test_same_seed_same_result(trained, base_job, tmp_path):
    result, out = trained
    # data reused from the same root; no flights or figures (they do not feed back into training)
    again = run(dataclasses.replace(base_job, eval_scenarios=(), plots=False), tmp_path, log=lambda *_: None)
    assert again["objective"] == result["objective"]
    assert again["fit"].keys() == result["fit"].keys()
    for name in NETWORKS:
        assert again["fit"][name]["val_loss"] == result["fit"][name]["val_loss"]
    a = torch.load(out / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "model.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [r["val_loss"] for r in read_csv(out / "metrics.csv")] == \
        [r["val_loss"] for r in read_csv(tmp_path / "metrics.csv")]


def test_speed_only_with_a_dagger_round(base_job, tmp_path):
    """networks=('speed',) leaves heading and pitch exactly the expert's, through a DAgger round too."""
    job = dataclasses.replace(base_job, networks=("speed",), dagger_rounds=1, eval_scenarios=(), plots=False,
                              optim=dataclasses.replace(OPTIM, epochs=5))
    result = run(job, tmp_path, log=lambda *_: None)
    assert set(result["fit"]) == {"speed"}
    assert result["fit"]["speed"]["epochs"] == 10  # 5 per round
    assert result["imitation_loss_ratio"] == pytest.approx(result["fit"]["speed"]["val_loss"]
                                                           / result["fit"]["speed"]["expert_val_loss"])
    expert = torch.load(tmp_path / "expert.pt", weights_only=True)["state_dict"]
    model = torch.load(tmp_path / "model.pt", weights_only=True)["state_dict"]
    for k in expert:
        if k.startswith(("nets.heading.", "nets.pitch.")):
            assert torch.equal(expert[k], model[k]), k
    assert not torch.equal(expert["nets.speed.consequent.w"], model["nets.speed.consequent.w"])
    rows = read_csv(tmp_path / "metrics.csv")
    assert {r["network"] for r in rows} == {"speed"}
    assert [(r["round"], r["epoch"]) for r in rows] == [(str(k), str(e)) for k in (0, 1) for e in range(1, 6)]
    fit = json.loads((tmp_path / "fit.json").read_text())
    assert len(fit["rounds"]) == 2
    assert fit["samples"] == result["samples"] > fit["rounds"][0]["speed"]["train_samples"] + \
        fit["rounds"][0]["speed"]["val_samples"]  # the visited states were added
    assert not list(tmp_path.glob("*.png"))  # plots=False


def test_split_by_episode_keeps_rollouts_whole():
    ep = np.repeat(np.arange(20), 5)
    ds = Dataset.from_arrays({"sonar": np.zeros((100, 5)), "target_angle": np.zeros((100, 2)),
                              "speed": np.zeros((100, 1)), "command": np.zeros((100, 3)), "episode": ep,
                              "plane": np.zeros(100)})
    train, val = split_by_episode(ds, 0.25, seed=0)
    assert (train ^ val).all()
    assert len(np.unique(ep[val])) == 5
    assert not set(ep[val]) & set(ep[train])
    assert np.array_equal(split_by_episode(ds, 0.25, seed=0)[1], val)  # seeded
    one = Dataset.from_arrays({k: v[:5] for k, v in dataclasses.asdict(ds).items()})
    with pytest.raises(ValueError, match="too few to hold out a validation set"):
        split_by_episode(one, 0.25, seed=0)


def test_progress_bars_draw_nothing_off_a_terminal(capsys):
    with bar(5, "round 0 speed", unit="epoch") as b:
        for _ in range(5):
            b.update(1)
            b.set_postfix_str("val 1")
    assert capsys.readouterr() == ("", "")


def test_stepped_counts_periods_and_passes_the_controller_through(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # the vehicle-side install: no tqdm, a no-op bar
    calls = []

    class Inner:
        def reset(self, ctx=None):
            calls.append(("reset", ctx))

        def observe(self, state, t_s):
            calls.append(("observe", t_s))

        def __call__(self, sonar, target_angle, speed):
            return np.tile([1.0, -2.0, 3.0], (len(sonar), 1))

    progress = bar(10)
    ctrl = Stepped(Inner(), progress)
    ctrl.reset("ctx")
    ctrl.observe(None, 2.0)
    for _ in range(3):
        out = ctrl(np.zeros((4, 5)), np.zeros((4, 2)), np.zeros((4, 1)))
    assert out.shape == (4, 3) and progress.n == 3 and calls == [("reset", "ctx"), ("observe", 2.0)]
    plain = Stepped(lambda s, t, v: np.zeros((len(s), 3)), progress)  # a bare function: nothing to pass on
    plain.reset()
    plain.observe(None, 0.0)
    assert max_periods([dataclasses.replace(open_water(), max_time_s=95.0)], 2.0) == 48


def test_train_job_checks():
    rb = {"heading": {}, "pitch": {}, "speed": {}}
    with pytest.raises(ValueError, match=r"unknown network\(s\) \['yaw'\]"):
        TrainJob(rule_base=rb, networks=("yaw",))
    with pytest.raises(ValueError, match="non-empty subset"):
        TrainJob(rule_base=rb, networks=())
    with pytest.raises(ValueError, match="val_fraction must be in"):
        TrainJob(rule_base=rb, val_fraction=0.0)


# ---- selection in closed loop -------------------------------------------------------------------------------


def _selection_job(networks=("heading",)) -> TrainJob:
    rules = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/rule_base/expert.yaml").read_text())
    return TrainJob(rule_base=rules, networks=networks,
                    closed_loop=ClosedLoopConfig(val_draws=1, val_worlds_per_kind=0))


def _turning_into_obstacles(state: dict) -> dict:
    """The heading network with every consequent negated: it turns towards what it should avoid."""
    bad = {k: v.clone() for k, v in state.items()}
    bad["nets.heading.consequent.w"] = -bad["nets.heading.consequent.w"]
    return bad


@pytest.mark.parametrize("bad_first", [False, True], ids=["bad-round", "bad-start"])
def test_select_keeps_the_candidate_that_flies_better(bad_first):
    """A heading network that turns into obstacles flies worse on the validation scenarios; ``select`` keeps
    the other one, whichever place it has in the candidates (the start, or the last round)."""
    from fnn_torch.training.pipeline import select

    job = _selection_job()
    model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))
    good = {k: v.clone() for k, v in model.state_dict().items()}
    bad = _turning_into_obstacles(good)
    candidates = [("expert", bad), ("round 0", good)] if bad_first else [("expert", good), ("round 0", bad)]
    lines = []
    chosen = select(model, candidates, job, log=lines.append)
    keep = "round 0" if bad_first else "expert"
    assert chosen["networks"]["heading"] == keep
    assert chosen["scores"][keep] > chosen["scores"]["round 0" if keep == "expert" else "expert"] + 1.0
    assert torch.equal(model.state_dict()["nets.heading.consequent.w"], good["nets.heading.consequent.w"])
    assert lines[-1] == f"selected: {chosen['networks']}"


def test_select_keeps_the_start_when_a_candidate_wins_by_one_flight():
    """The start's heading turns a little too weakly (consequents x 0.6) and collides in one of the 34
    validation flights; the last round (the right networks) flies them all safely. It scores higher, but
    by one flight's collision: 1.4 standard errors of the paired difference, within the noise of the
    draws, so ``select`` keeps the start, whole and network by network."""
    from fnn_torch.training.pipeline import select

    job = _selection_job()
    model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))
    good = {k: v.clone() for k, v in model.state_dict().items()}
    start = {k: v.clone() for k, v in good.items()}
    start["nets.heading.consequent.w"] = start["nets.heading.consequent.w"] * 0.6
    chosen = select(model, [("expert", start), ("round 0", good)], job, log=lambda *_: None)
    assert chosen["scores"]["round 0"] > chosen["scores"]["expert"]
    assert chosen["networks"] == {"heading": "expert", "pitch": "expert", "speed": "expert"}
    assert torch.equal(model.state_dict()["nets.heading.consequent.w"], start["nets.heading.consequent.w"])


def test_select_swaps_in_one_better_network_alone():
    """The start turns too weakly (heading consequents x 0.3: it collides in 4 of the 34 flights, a gain
    beyond the noise of the draws; at x 0.6 it is one collision, 1.4 standard errors, and no swap would be
    kept); the last round has the right heading network but a speed network that never moves (x 0), so as a
    whole it flies worse than the start.
    ``select`` keeps the start, then swaps in the round's heading network alone (the one being trained).
    With a background process, the candidates fly there while the swaps into the start fly here; once the
    heading swap is kept, the pitch and speed swaps are flown again onto it: the same choice and scores."""
    from fnn_torch.background import Background
    from fnn_torch.training.pipeline import select

    job = _selection_job()
    model = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base))
    good = {k: v.clone() for k, v in model.state_dict().items()}
    start = {k: v.clone() for k, v in good.items()}
    start["nets.heading.consequent.w"] = start["nets.heading.consequent.w"] * 0.3
    last = {k: v.clone() for k, v in good.items()}
    last["nets.speed.consequent.w"] = last["nets.speed.consequent.w"] * 0.0
    lines = []
    chosen = select(model, [("expert", start), ("round 0", last)], job, log=lines.append)
    assert chosen["scores"]["expert"] > chosen["scores"]["round 0"]
    assert chosen["networks"] == {"heading": "round 0", "pitch": "expert", "speed": "expert"}
    assert chosen["score"] > chosen["scores"]["expert"]
    state = model.state_dict()
    assert torch.equal(state["nets.heading.consequent.w"], good["nets.heading.consequent.w"])
    assert torch.equal(state["nets.speed.consequent.w"], good["nets.speed.consequent.w"])
    # every network tried: the heading swap is kept, then the pitch and speed swaps are flown onto it
    job = dataclasses.replace(job, networks=("heading", "pitch", "speed"))
    runs = []
    for elsewhere in (False, True):
        flown, lines = build_model(model_spec(job.vehicle, job.sonar, job.net, job.rule_base)), []
        with Background(elsewhere) as background:
            runs.append((select(flown, [("expert", start), ("round 0", last)], job, log=lines.append,
                                background=background), lines, flown.state_dict()))
    (here, lines, state), (there, lines_there, state_there) = runs
    assert here == there and lines == lines_there and len(lines) == 6  # two candidates, three swaps, the choice
    assert here["networks"]["heading"] == "round 0"
    assert all(torch.equal(a, b) for a, b in zip(state.values(), state_there.values(), strict=True))
