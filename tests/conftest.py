"""Shared test settings: hypothesis reproducible and without an on-disk example database or deadlines (no
timing asserts), torch on one thread (tiny ops: on a busy 2-core machine, thread hand-offs cost more
than the work), and the default run (``default_run``), whose shipped controller the closed-loop claims fly.

Hypothesis runs derandomised by default (profile ``ci``: the same examples on every run and machine, so a
failure replays). ``HYPOTHESIS_PROFILE=explore`` draws fresh examples; a failure then prints the seed to
replay it with ``--hypothesis-seed``.
"""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
TORCH_THREADS = torch.get_num_threads()  # torch's own default, as `python train.py` runs

settings.register_profile("ci", database=None, deadline=None, max_examples=100, derandomize=True,
                          print_blob=True)
settings.register_profile("explore", database=None, deadline=None, max_examples=100, print_blob=True)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci")
settings.load_profile(PROFILE)


def pytest_report_header(config):
    return f"hypothesis profile: {PROFILE} (HYPOTHESIS_PROFILE=explore for fresh examples)"


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread():
    prev = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(prev)


def source_key() -> str:
    """A hash of everything that decides what ``python train.py`` ships: the package, train.py, configs."""
    h = hashlib.sha256()
    files = [*ROOT.joinpath("fnn_torch").rglob("*.py"), *ROOT.joinpath("configs").rglob("*.yaml"), ROOT / "train.py"]
    for f in sorted(files):
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()[:16]


@pytest.fixture(scope="session")
def default_run(request, tmp_path_factory) -> Path:
    """The run directory of ``python train.py`` with its defaults: the controller the project ships.

    Made once per version of the source (``source_key``) and kept in pytest's cache directory, so a second
    test session on the same source reuses it; a clean clone (CI) trains it once, under a minute here.
    The job is composed from ``configs/`` as train.py composes it, with torch's default threads."""
    cache = getattr(request.config, "cache", None)  # absent with -p no:cacheprovider
    base = cache.mkdir("default_run") if cache is not None else tmp_path_factory.mktemp("default_run")
    done = base / source_key()
    if (done / "result.json").is_file():
        return done
    work = tmp_path_factory.mktemp("default_run_work") / "run"
    torch.set_num_threads(TORCH_THREADS)
    try:
        train_in_process(f"data.root={base / 'data'}", out=work)
    finally:
        torch.set_num_threads(1)
    for stale in base.iterdir():  # runs of older sources
        if stale.is_dir() and stale.name != "data":
            shutil.rmtree(stale, ignore_errors=True)
    partial = base / f".{done.name}.partial"  # beside done (a leftover went with the stale runs): one atomic rename
    shutil.move(str(work), str(partial))
    os.replace(partial, done)
    return done


#: the test modules that take longest, longest first: sent to the workers first, so that no long module is
#: left for the end while the other workers idle (longest-processing-time-first scheduling)
LONG_FIRST = ("test_no_lost_work", "test_sweep", "test_pipeline", "test_closed_loop_training", "test_remus",
              "test_config", "test_readme", "test_bad_input", "test_replay")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``--dist loadgroup``) a module's tests go to one worker, so its module-scoped
    fixtures are made once; every test of the default run goes to one worker too, so the run is trained once
    while the other workers go on with the rest. The default run's group is sent first, then ``LONG_FIRST``."""
    def group(item) -> str:
        return "default_run" if "default_run" in getattr(item, "fixturenames", ()) else item.module.__name__

    order = {name: k for k, name in enumerate(("default_run", *LONG_FIRST))}
    items.sort(key=lambda item: order.get(group(item), len(order)))  # stable: the collection order within
    for item in items:
        item.add_marker(pytest.mark.xdist_group(group(item)))


def cli_env() -> dict:
    """The environment of a command-line test: Hydra's one-line errors, one BLAS thread, no display."""
    return {**os.environ, "HYDRA_FULL_ERROR": "0", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def train_in_process(*overrides: str, out: Path, resume: bool = False) -> list[str]:
    """What ``python train.py *overrides`` does with the run folder ``out`` (``resume``: what ``python train.py
    resume=out`` does), composed from ``configs/`` in this process; returns the run's log lines."""
    from hydra import compose, initialize_config_dir

    from fnn_torch.config import build_job, register, resumed_config
    from fnn_torch.training.pipeline import run

    if resume:
        cfg = resumed_config(str(out))
    else:
        register()
        with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
            cfg = compose(config_name="train", overrides=list(overrides))
    logs: list[str] = []
    run(build_job(cfg), out, log=logs.append, resume=resume)
    return logs


def assert_drawn(path: Path, min_px: int = 300) -> None:
    """A figure that draws something: a PNG that decodes, at least ``min_px`` across, not one flat colour."""
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert min(img.shape[:2]) >= min_px, (path, img.shape)
    ink = (img[..., :3].min(axis=2) < 0.5).mean()  # dark pixels: lines, text, markers
    assert 0.001 < ink < 0.9 and img[..., :3].std() > 0.02, (path, ink)


@pytest.fixture(scope="session")
def drawn():
    """``assert_drawn``."""
    return assert_drawn


@pytest.fixture(scope="session")
def train_here():
    """``train_in_process``: a run of train.py's job without a new interpreter."""
    return train_in_process


@contextmanager
def shared(tmp_path_factory, name: str):
    """A folder ``name`` shared by every worker of this test session (pytest-xdist's workers each have a
    base temp below one common folder), held under a file lock: the first to enter makes what is in it,
    the others find it made."""
    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    with FileLock(str(root / f"{name}.lock")):
        yield root / name


@pytest.fixture(scope="session")
def smoke(tmp_path_factory) -> SimpleNamespace:
    """The README's ``python train.py experiment=smoke``, as a subprocess, once for the whole test session:
    the tiny run of every test that needs "a run", and with ``data`` the one folder of the smoke config's data,
    reused by every test that trains that config. ``proc`` holds its exit code and output."""
    with shared(tmp_path_factory, "smoke") as folder:
        out, data, record = folder / "run", folder / "data", folder / "proc.json"
        if not record.is_file():
            proc = subprocess.run([sys.executable, "train.py", "experiment=smoke", f"hydra.run.dir={out}",
                                   f"data.root={data}"], cwd=ROOT, capture_output=True, text=True, timeout=600,
                                  env=cli_env())
            record.write_text(json.dumps({"returncode": proc.returncode, "stdout": proc.stdout,
                                          "stderr": proc.stderr}))
        proc = SimpleNamespace(**json.loads(record.read_text()))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return SimpleNamespace(proc=proc, out=out, data=data)
