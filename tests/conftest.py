"""Shared test settings: hypothesis reproducible and without an on-disk example database or deadlines (no
timing asserts), torch on one thread (tiny ops: on a busy 2-core machine, thread hand-offs cost more
than the work), and the default run (``default_run``), whose shipped controller the closed-loop claims fly.

Hypothesis runs derandomised by default (profile ``ci``: the same examples on every run and machine, so a
failure replays). ``HYPOTHESIS_PROFILE=explore`` draws fresh examples; a failure then prints the seed to
replay it with ``--hypothesis-seed``.
"""

import hashlib
import os
import shutil
from pathlib import Path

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
    test session on the same source reuses it; a clean clone (CI) trains it once, about 1.5 minutes here.
    The job is composed from ``configs/`` as train.py composes it, with torch's default threads."""
    from hydra import compose, initialize_config_dir

    from fnn_torch.config import build_job, register
    from fnn_torch.training.pipeline import run

    cache = getattr(request.config, "cache", None)  # absent with -p no:cacheprovider
    base = cache.mkdir("default_run") if cache is not None else tmp_path_factory.mktemp("default_run")
    done = base / source_key()
    if (done / "result.json").is_file():
        return done
    register()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=[f"data.root={base / 'data'}"])
    job = build_job(cfg)
    work = tmp_path_factory.mktemp("default_run_work") / "run"
    torch.set_num_threads(TORCH_THREADS)
    try:
        run(job, work, log=lambda *_: None)
    finally:
        torch.set_num_threads(1)
    for stale in base.iterdir():  # runs of older sources
        if stale.is_dir() and stale.name != "data":
            shutil.rmtree(stale, ignore_errors=True)
    partial = base / f".{done.name}.partial"  # beside done (a leftover went with the stale runs): one atomic rename
    shutil.move(str(work), str(partial))
    os.replace(partial, done)
    return done
