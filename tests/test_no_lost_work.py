"""No lost work: a run never writes over another, and a diverging fit leaves its last good model on disk."""

import pytest
import torch
import yaml

from fnn_torch.data.typical import TypicalConfig
from fnn_torch.training.checkpoint import load_checkpoint
from fnn_torch.training.fit import FitConfig
from fnn_torch.training.pipeline import TrainJob, run

RULES = yaml.safe_load(open("configs/rule_base/expert.yaml"))
TINY = TypicalConfig(worlds_per_kind=1, vehicles_per_world=4, episode_time_s=40.0)


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return str(tmp_path_factory.mktemp("data"))


def job(data_root, **kw) -> TrainJob:
    return TrainJob(rule_base=RULES, data=TINY, optim=kw.pop("optim", FitConfig(epochs=2, batch_size=512)),
                    select_closed_loop=False, plots=False, data_root=data_root, **kw)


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
