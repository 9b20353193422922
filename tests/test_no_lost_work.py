"""No lost work: a run never writes over another, and a diverging fit leaves its last good model on disk."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import yaml

from fnn_torch.data.typical import TypicalConfig
from fnn_torch.training.checkpoint import load_checkpoint
from fnn_torch.training.closed_loop import ClosedLoopConfig
from fnn_torch.training.fit import FitConfig
from fnn_torch.training.pipeline import TrainJob, run

ROOT = Path(__file__).resolve().parents[1]
RULES = yaml.safe_load((ROOT / "configs/rule_base/expert.yaml").read_text())
TINY = TypicalConfig(worlds_per_kind=1, vehicles_per_world=4, episode_time_s=40.0)


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("data"))


def job(data_root, **kw) -> TrainJob:
    return TrainJob(rule_base=RULES, data=TINY, optim=kw.pop("optim", FitConfig(epochs=2, batch_size=512)),
                    select_closed_loop=kw.pop("select_closed_loop", False), plots=False, data_root=data_root,
                    closed_loop=kw.pop("closed_loop", ClosedLoopConfig(method="none")), **kw)


def test_a_run_never_writes_into_another_runs_directory(tmp_path, data_root):
    run(job(data_root), tmp_path, log=lambda *_: None)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    with pytest.raises(FileExistsError, match="another run"):
        run(job(data_root, seed=1), tmp_path, log=lambda *_: None)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before


def test_diverging_training_stops_with_a_clear_message_and_keeps_the_last_good_model(tmp_path, data_root):
    absurd = FitConfig(method="gd", lr_w=1e30, lr_c=1e30, lr_sigma=1e30, epochs=5, batch_size=512)
    with pytest.raises(FloatingPointError, match="last good model is saved"):
        run(job(data_root, optim=absurd), tmp_path, log=lambda *_: None)
    model, payload = load_checkpoint(tmp_path / "diverged.pt")
    assert payload["extra"]["kind"] == "diverged"
    assert all(torch.isfinite(p).all() for p in model.parameters())
    assert not (tmp_path / "model.pt").exists()


def assert_same_run(a_dir, b_dir) -> None:
    """Two runs ended with the same weights and the same objective."""
    import json

    a, _ = load_checkpoint(a_dir / "model.pt")
    b, _ = load_checkpoint(b_dir / "model.pt")
    for (name, pa), pb in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(pa, pb), name
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a_dir, b_dir))
    assert ra["objective"] == rb["objective"]


def _killable(*args) -> subprocess.Popen:
    """``python train.py *args`` in a process of its own, to be killed (one torch thread, as in this session)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "train.py", *args], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


@pytest.mark.slow
def test_a_run_killed_with_sigkill_resumes_to_the_same_result(tmp_path, smoke, train_here):
    slow = ["experiment=smoke", "optim=adam", "optim.epochs=15", "optim.batch_size=32", "optim.patience=null",
            "evaluate=false", "plots=false", "closed_loop=none", f"data.root={smoke.data}"]
    train_here(*slow, out=tmp_path / "whole")

    killed = tmp_path / "killed"
    proc = _killable(*slow, f"hydra.run.dir={killed}")
    deadline = time.time() + 120
    while not (killed / "progress.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)  # the first network is done, the others are not
    proc.wait()
    assert not (killed / "result.json").exists() and not (killed / "model.pt").exists()

    assert any(line.startswith("resuming") for line in train_here(out=killed, resume=True))
    assert_same_run(tmp_path / "whole", killed)
    csv_a = (tmp_path / "whole" / "metrics.csv").read_text().splitlines()
    csv_b = (killed / "metrics.csv").read_text().splitlines()
    # each epoch logged once, with the same losses (round, network, epoch, train_loss, val_loss; not timings)
    assert [r.split(",")[:5] for r in csv_a] == [r.split(",")[:5] for r in csv_b]


def test_resume_refuses_a_finished_run_and_a_missing_one(tmp_path, data_root):
    run(job(data_root), tmp_path / "done", log=lambda *_: None)
    with pytest.raises(FileExistsError, match="nothing to resume"):
        run(job(data_root), tmp_path / "done", log=lambda *_: None, resume=True)
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        run(job(data_root), tmp_path / "missing", log=lambda *_: None, resume=True)


@pytest.mark.slow
def test_a_run_killed_during_the_closed_loop_stage_resumes_from_its_last_generation(tmp_path, smoke, train_here):
    args = ["experiment=smoke", "evaluate=false", "plots=false", "closed_loop.generations=4",
            f"data.root={smoke.data}"]
    train_here(*args, out=tmp_path / "whole")

    killed = tmp_path / "killed"
    proc = _killable(*args, f"hydra.run.dir={killed}")
    deadline = time.time() + 200
    while proc.poll() is None and time.time() < deadline:
        if generations_done(killed) >= 1:
            break
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)  # at least one generation done, the last one not
    proc.wait()
    assert not (killed / "result.json").exists()
    done = generations_done(killed)
    assert 1 <= done < 4

    assert f"closed loop: resuming after generation {done}" in train_here(out=killed, resume=True)
    assert_same_run(tmp_path / "whole", killed)
    assert (tmp_path / "whole" / "closed_loop_validation.csv").read_text() == \
        (killed / "closed_loop_validation.csv").read_text()


def generations_done(run_dir: Path) -> int:
    """The generations of the closed-loop stage recorded in a run's state (0 before the first)."""
    from fnn_torch.training.closed_loop import state

    try:
        saved = state.load(run_dir)
    except (ValueError, OSError):  # caught between the arrays and the JSON that names them
        return 0
    return 0 if saved is None else saved["generation"]


class Interrupted(Exception):
    """Stands for a kill at a log line: everything after it is lost, what was saved before stays."""


def _interrupting(prefix: str):
    def log(line: str) -> None:
        if line.startswith(prefix):
            raise Interrupted(line)
    return log


DAGGER = {"dagger_rounds": 1, "select_closed_loop": True,
          "closed_loop": ClosedLoopConfig(method="none", val_worlds_per_kind=0, val_draws=1)}


@pytest.fixture(scope="module")
def whole_dagger_run(tmp_path_factory, data_root):
    out = tmp_path_factory.mktemp("whole")
    return run(job(data_root, **DAGGER), out, log=lambda *_: None), out


@pytest.mark.slow
@pytest.mark.parametrize("stop_at", ["dagger round 1", "round 1 pitch", "closed-loop validation, round 1"],
                         ids=["before-the-dagger-round", "inside-it", "during-selection"])
def test_a_run_stopped_at_any_step_resumes_to_the_same_result(tmp_path, data_root, whole_dagger_run, stop_at):
    """With a DAgger round and selection in closed loop: stopped before the DAgger round trains, after its
    heading network, or in the middle of selection, the resumed run ends with the uninterrupted run's
    weights, objective and selection."""
    whole, whole_dir = whole_dagger_run
    with pytest.raises(Interrupted):
        run(job(data_root, **DAGGER), tmp_path, log=_interrupting(stop_at))
    assert not (tmp_path / "result.json").exists() and not (tmp_path / "model.pt").exists()
    logs: list = []
    again = run(job(data_root, **DAGGER), tmp_path, log=logs.append, resume=True)
    assert any(line.startswith("resuming") for line in logs)
    assert_same_run(whole_dir, tmp_path)
    assert again["selection"] == whole["selection"]
    assert (tmp_path / "metrics.csv").read_text().count("\n") == (whole_dir / "metrics.csv").read_text().count("\n")


def test_a_resumed_runs_story_goes_on_in_its_own_train_log(tmp_path):
    """``python train.py resume=<run>``: the log Hydra opens in the invocation's fresh folder moves to the
    resumed run's ``train.log`` (appended), and the fresh folder, which holds nothing else, goes."""
    import logging

    from scripts import load_script

    run, fresh = tmp_path / "run", tmp_path / "fresh"
    run.mkdir()
    (run / "train.log").write_text("the first part\n")
    (fresh / ".hydra").mkdir(parents=True)
    opened = logging.FileHandler(fresh / "train.log")  # as Hydra's job logging opens it
    opened.setFormatter(logging.Formatter("%(message)s"))
    root = logging.getLogger()
    root.addHandler(opened)
    try:
        load_script("train")._log_into(run, fresh)
        logging.getLogger("fnn_torch.train").warning("the resumed part")
    finally:
        for h in [h for h in root.handlers if isinstance(h, logging.FileHandler)
                  and Path(h.baseFilename).parent in (run.resolve(), fresh.resolve())]:
            root.removeHandler(h)
            h.close()
    assert (run / "train.log").read_text() == "the first part\nthe resumed part\n"
    assert not fresh.exists()
