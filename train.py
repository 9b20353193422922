"""Main job: ``python train.py [group=option ...] [key=value ...]`` (Hydra; ``-m`` for sweeps).

Generates (or reuses) the typical-environment data, trains the heading, pitch and speed networks by
imitation and then in closed loop, and flies the result through the configured scenarios next to the
baselines. Returns the shipped controller's closed-loop validation score (higher is better) for sweepers.

The run's story goes to Python's ``logging`` (the console and the run's ``train.log``). A bad input ends
in one line on stderr and exit code 2: a run that fails before any work removes its fresh directory, one
that fails during the work keeps it, with ``failed.txt`` and the error in ``train.log``.
"""

from __future__ import annotations

import logging
import shutil
import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from fnn_torch.config import build_job, register

register()
log = logging.getLogger("fnn_torch.train")
BAD_INPUT = (ValueError, TypeError, FileNotFoundError, FileExistsError)
_task_started = False  # Hydra exits 1 on an override it cannot compose (a typo), before main is called


@hydra.main(config_path=str(Path(__file__).resolve().parent / "configs"), config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> float:
    global _task_started
    _task_started = True
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    from fnn_torch.config import resumed_config
    from fnn_torch.sim.episode import outcome_text
    from fnn_torch.training.pipeline import run

    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode == RunMode.MULTIRUN:
        tag_job_lines(hydra_cfg.job.num)
    out, resume = hydra_cfg.runtime.output_dir, bool(cfg.resume)
    fresh = Path(out)
    try:
        if resume:  # python train.py resume=<run dir>: the interrupted run's own config, into its own directory
            out, cfg = cfg.resume, resumed_config(cfg.resume)
        job = build_job(cfg)  # every value and the rule base are checked here, before any work starts
    except BAD_INPUT as err:
        _discard(fresh)  # nothing was done: no directory is left behind
        _fail(err)
    if resume:
        _log_into(Path(out), fresh)
    try:
        result = run(job, out, log=log.info, resume=resume)
    except (*BAD_INPUT, FloatingPointError) as err:
        log.error("%s", err)
        if not isinstance(err, FileExistsError) and Path(out).is_dir():  # never marks another or a finished run
            (Path(out) / "failed.txt").write_text(f"{type(err).__name__}: {err}\n")
        _fail(err)
    for name, s in result["eval"].items():
        log.info("%9s: %s", name, outcome_text(s))
    log.info("objective %.4f (%.0f s); wrote %s", result["objective"], result["seconds"], out)
    return result["objective"]


def tag_job_lines(num: int) -> None:
    """Prefix every log line of this process with ``[job <num>]``: a sweep's jobs share one console."""
    for handler in logging.getLogger().handlers:
        handler.setFormatter(logging.Formatter(f"[%(asctime)s][job {num}][%(name)s][%(levelname)s] - %(message)s"))


def _fail(err: Exception):
    print(f"train.py: {err}", file=sys.stderr)
    raise SystemExit(2)


def _log_into(run_dir: Path, fresh: Path) -> None:
    """A resumed run's story goes on in its own ``train.log``: the log file Hydra opened in this invocation's
    fresh folder moves there (appending), and the fresh folder, which then holds nothing else, is removed."""
    root = logging.getLogger()
    for handler in list(root.handlers):
        if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).parent == fresh.resolve():
            moved = logging.FileHandler(run_dir / "train.log", mode="a")
            moved.setFormatter(handler.formatter)
            moved.setLevel(handler.level)
            root.addHandler(moved)
    _discard(fresh)


def _discard(run_dir: Path) -> None:
    """Remove a run directory that holds nothing but Hydra's own files and the log (its log closed first)."""
    if run_dir.is_dir() and {p.name for p in run_dir.iterdir()} <= {".hydra", "train.log"}:
        root = logging.getLogger()
        for handler in list(root.handlers):
            if isinstance(handler, logging.FileHandler) and Path(handler.baseFilename).parent == run_dir.resolve():
                root.removeHandler(handler)
                handler.close()
        shutil.rmtree(run_dir, ignore_errors=True)


def cli(argv: list[str] | None = None) -> int:
    """``python train.py *argv``; returns the exit code: 0, or 2 for bad input (Hydra's own errors on an
    override it cannot compose included, which it reports with 1)."""
    global _task_started
    _task_started = False
    saved = sys.argv
    if argv is not None:
        sys.argv = [saved[0], *argv]
    try:
        args = [a for a in sys.argv[1:] if a not in ("-m", "--multirun")]
        if not any(a.startswith("-") for a in args):  # --help, --cfg, ...: Hydra's own
            from fnn_torch.config import override_error

            line = override_error(args)
            if line:
                print(f"train.py: {line}", file=sys.stderr)
                return 2
        main()
    except SystemExit as stop:  # Hydra has printed its one-line message: a bad override is bad input
        if isinstance(stop.code, str):  # a message instead of a code: say it, and fail as Python would
            print(stop.code, file=sys.stderr)
            return 1
        return 2 if stop.code == 1 and not _task_started else int(stop.code or 0)
    finally:
        sys.argv = saved
    return 0


if __name__ == "__main__":
    raise SystemExit(cli())
