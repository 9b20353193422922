"""``python train.py`` end to end in temporary directories: one run, a two-job sweep (joblib), the summary.

One launcher is enough here: the sweep path (job folders, the summary callback, job-tagged logs) is the
launcher's business only in how jobs are started; submitit's own launch is Hydra's plugin, tested there.
"""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from fnn_torch.sweep import SweepSummary, job_labels, summarise

ROOT = Path(__file__).resolve().parents[1]
# A sweep needs no flights to be summarised, nor a closed-loop stage; the single run does fly (experiment=smoke as
# it is).
FAST = ["experiment=smoke", "evaluate=false", "closed_loop=none"]


def train(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "train.py", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def data_root(smoke) -> Path:
    """The smoke config's data folder of the session, made by its smoke run and reused by the sweeps."""
    return smoke.data


@pytest.fixture(scope="module")
def single_run(smoke):
    """``python train.py experiment=smoke`` (the session's smoke run, ``conftest.smoke``)."""
    return smoke.proc, smoke.out


def test_single_run_end_to_end(single_run, data_root):
    proc, out = single_run
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    assert set(result["fit"]) == {"heading", "pitch", "speed"}
    ratios = [f["val_loss"] / f["expert_val_loss"] for f in result["fit"].values()]
    assert result["imitation_loss_ratio"] == pytest.approx(sum(ratios) / 3)
    assert result["objective"] == result["validation"]["score"]  # flight, not imitation
    assert "shipping: {" in proc.stdout + proc.stderr
    assert all(r <= 1.0 for r in ratios)  # best-on-validation: never worse than the expert it starts from
    assert all(f["epochs"] == 3 for f in result["fit"].values())  # experiment=smoke
    assert f"objective {result['objective']:.4f}" in proc.stdout
    assert re.search(r"trained: \d+ goal, \d+ collision, \d+ timeout of 1\b", proc.stdout)  # outcomes, timeouts too
    log = (out / "train.log").read_text()
    assert "shipping: {" in log and f"objective {result['objective']:.4f}" in log  # the whole story
    overrides = yaml.safe_load((out / ".hydra" / "overrides.yaml").read_text())
    assert overrides == ["experiment=smoke", f"data.root={data_root}"]  # hydra.* overrides go to hydra.yaml
    assert (out / "metrics.csv").is_file() and (out / "model.pt").is_file()
    assert len(list(data_root.glob("typical-*/samples.npz"))) == 1
    # the config trains, so what ships is not the expert rules: the selection says so, and the files differ
    assert "expert" not in result["selection"]["networks"].values()
    import onnx
    from onnx import numpy_helper

    weights = {name: {i.name: numpy_helper.to_array(i) for i in onnx.load(out / f"{name}.onnx").graph.initializer}
               for name in ("controller", "expert")}
    assert any(not (weights["controller"][k] == v).all() for k, v in weights["expert"].items())


def check_sweep(sweep: Path, proc: subprocess.CompletedProcess, drawn) -> None:
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p for p in sweep.iterdir() if (p / ".hydra").is_dir())
    assert [p.name for p in jobs] == ["0", "1"]
    objectives = {}
    for job in jobs:
        lr = yaml.safe_load((job / ".hydra" / "overrides.yaml").read_text())
        objectives[next(o for o in lr if o.startswith("optim.lr_c="))] = \
            json.loads((job / "result.json").read_text())["objective"]
    assert set(objectives) == {"optim.lr_c=0.001", "optim.lr_c=0.01"}
    assert objectives["optim.lr_c=0.001"] != objectives["optim.lr_c=0.01"]  # the override reached the job
    table = (sweep / "summary.md").read_text()
    for ov, obj in objectives.items():
        line = next(ln for ln in table.splitlines() if ov in ln)
        assert f"| {obj:.4f} |" in line
        assert "| ok |" in line
    with open(sweep / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["job"] for r in rows] == ["0", "1"]
    for job in jobs:  # a job's lines carry its number (the jobs share one console)
        assert f"][job {job.name}][fnn_torch.train][INFO] - shipping: {{" in (job / "train.log").read_text()
    drawn(sweep / "learning_curves.png")


@pytest.mark.slow
def test_multirun_joblib(tmp_path, data_root, single_run, drawn):
    sweep = tmp_path / "sweep"
    proc = train("-m", *FAST, "optim.lr_c=0.001,0.01", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
                 f"hydra.sweep.dir={sweep}", f"data.root={data_root}")
    check_sweep(sweep, proc, drawn)


# --- the summary itself, on hand-made job folders -------------------------------------------------------------


def fake_job(sweep: Path, name: str, overrides: list[str], objective: float | None, curve=()) -> None:
    job = sweep / name
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    if objective is not None:
        (job / "result.json").write_text(json.dumps({
            "objective": objective, "seconds": 12.3, "fit": {"speed": {"val_loss": objective / 2}},
            "eval": {"trained": {"success_rate": 0.5}}}))
    if curve:
        rows = "".join(f"0,speed,{e + 1},1.0,{v},0.01,0.002,0.002,0.1\n" for e, v in enumerate(curve))
        (job / "metrics.csv").write_text("round,network,epoch,train_loss,val_loss,lr_w,lr_c,lr_sigma,seconds\n" + rows)


def test_summarise_by_hand(tmp_path, drawn):
    fake_job(tmp_path, "10", ["optim.lr_w=0.3"], 0.25, curve=(2.0, 1.0))
    fake_job(tmp_path, "2", ["optim.lr_w=0.1", "seed=1"], 0.5, curve=(2.0, 1.5))
    fake_job(tmp_path, "3", ["optim.lr_w=9"], None)  # a job that failed
    (tmp_path / ".submitit").mkdir()  # launcher folders are not jobs
    table = summarise(tmp_path)
    lines = table.read_text().splitlines()
    assert lines[2] == "| job | overrides | status | objective | seconds | speed_val_loss | trained_success |"
    assert lines[4:] == [
        "| 2 | optim.lr_w=0.1 seed=1 | ok | 0.5000 | 12 | 0.25 | 0.50 |",
        "| 3 | optim.lr_w=9 | failed |  |  |  |  |",  # numeric order: 2, 3, 10
        "| 10 | optim.lr_w=0.3 | ok | 0.2500 | 12 | 0.125 | 0.50 |",
    ]
    with open(tmp_path / "summary.csv") as f:
        assert [r["job"] for r in csv.DictReader(f)] == ["2", "3", "10"]
    drawn(tmp_path / "learning_curves.png")


def test_job_labels_name_the_overrides_that_differ(tmp_path):
    fake_job(tmp_path, "0", ["experiment=smoke", "optim.lr_c=0.001"], 0.5)
    fake_job(tmp_path, "1", ["experiment=smoke", "optim.lr_c=0.01", "seed=1"], 0.5)
    labels = job_labels([tmp_path / "0", tmp_path / "1"])
    assert labels == {tmp_path / "0": "0: optim.lr_c=0.001", tmp_path / "1": "1: optim.lr_c=0.01 seed=1"}
    assert job_labels([tmp_path / "1"]) == {tmp_path / "1": "1: experiment=smoke optim.lr_c=0.01 seed=1"}


def test_sweep_callback_respects_plots(tmp_path):
    fake_job(tmp_path, "0", ["optim.lr_w=0.1"], 0.5, curve=(1.0, 0.5))
    SweepSummary().on_multirun_end(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}, "plots": False}))
    assert "| 0 | optim.lr_w=0.1 | ok | 0.5000 |" in (tmp_path / "summary.md").read_text()
    assert not (tmp_path / "learning_curves.png").exists()


def test_a_run_pointed_at_an_old_run_directory_moves_to_a_fresh_one(tmp_path, single_run, data_root):
    import shutil

    run_dir = shutil.copytree(single_run[1], tmp_path / "run")  # a finished run of train.py
    record = {p.name: p.read_bytes() for p in (run_dir / ".hydra").iterdir()}
    model = (run_dir / "model.pt").read_bytes()
    second = train(*FAST, "plots=false", "optim=adam", f"hydra.run.dir={run_dir}", f"data.root={data_root}")
    assert second.returncode == 0, second.stderr
    assert {p.name: p.read_bytes() for p in (run_dir / ".hydra").iterdir()} == record  # the old record is intact
    assert (run_dir / "model.pt").read_bytes() == model
    assert (tmp_path / "run-1" / "result.json").is_file()  # the new run went next to it


def test_a_run_that_fails_during_the_work_is_marked_failed(tmp_path, data_root):
    proc = train("experiment=smoke", "optim=gd", "optim.lr_w=1e30", "optim.lr_c=1e30", "optim.lr_sigma=1e30",
                 f"hydra.run.dir={tmp_path / 'run'}", f"data.root={data_root}")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    failed = (tmp_path / "run" / "failed.txt").read_text()
    assert failed.startswith("FloatingPointError:") and "last good model is saved" in failed
    assert "last good model is saved" in (tmp_path / "run" / "train.log").read_text()


def test_export_without_o_writes_a_free_name_and_no_absolute_path_ships(single_run, tmp_path, capsys):
    """``python export.py <run>`` twice and once with ``--contract 1 -o``: the first from the command line,
    the others through export.py's ``main`` in this process."""
    import shutil

    import onnx
    from scripts import load_script

    out = shutil.copytree(single_run[1], tmp_path / single_run[1].name)  # the session's run stays as it was
    proc = subprocess.run([sys.executable, "export.py", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out / 'exported.onnx'}" in proc.stdout
    export = load_script("export")
    capsys.readouterr()
    assert export.main([str(out)]) == 0
    assert f"wrote {out / 'exported-1.onnx'}" in capsys.readouterr().out
    assert export.main([str(out), "--contract", "1", "-o", str(out / "v1.onnx")]) == 0
    for f, contract in (("controller.onnx", "/5"), ("exported.onnx", "/5"), ("exported-1.onnx", "/5"),
                        ("v1.onnx", "/1")):
        props = {p.key: p.value for p in onnx.load(out / f).metadata_props}
        assert props["run"] == out.name  # the run's id, not the training machine's absolute path
        assert "/" not in props["run"] or not props["run"].startswith("/")
        assert props["contract"] == f"fnn_torch.controller{contract}"


def test_run_id_is_the_path_below_runs():
    from fnn_torch.training.pipeline import run_id

    assert run_id("/home/me/fnn/runs/2026-12-16/07-43-47-123") == "2026-12-16/07-43-47-123"
    assert run_id("/home/me/fnn/runs/multirun/2026-12-16/07-43/3") == "multirun/2026-12-16/07-43/3"
    assert run_id("/tmp/elsewhere/run") == "run"
