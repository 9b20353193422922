"""The README's code works as written, and so does that of the pages in docs/: every Python block runs, and
every shell command either runs (the cheap ones, in a temporary folder) or is checked against the program it
calls (the long ones).

``runs/<date>/<time>`` in the README stands for a run folder: here it is the folder of the README's own
``python train.py experiment=smoke``, run once for this module.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = "".join(p.read_text() for p in sorted((ROOT / "docs").glob("*.md")) if p.name != "results.md")
RUN = "runs/<date>/<time>"
# run as written (with their outputs sent to a temporary folder); everything else is checked, not run
CHEAP_MODULES = {"fnn_torch.explain", "fnn_torch.demo", "export.py"}
LONG_FLAGS = {"--faults"}  # an evaluate line with these is only checked against --help


def blocks(lang: str, docs: bool = False) -> list[str]:
    """The README's ``lang`` blocks (then those of docs/*.md with ``docs``)."""
    return re.findall(rf"```{lang}\n(.*?)```", README + (DOCS if docs else ""), flags=re.S)


def commands() -> list[str]:
    """Every ``python ...`` line of the bash blocks of the README and docs/, comments removed."""
    out = []
    for block in blocks("bash", docs=True):
        for line in block.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line.startswith("python "):
                out.append(line)
    return out


def env() -> dict:
    return {**os.environ, "HYDRA_FULL_ERROR": "0", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def run(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env=env())


@pytest.fixture(scope="module")
def smoke_run(smoke) -> Path:
    """The folder of the README's ``python train.py experiment=smoke``: the session's smoke run
    (``conftest.smoke``) is that line as written, into a temporary run folder."""
    assert "python train.py experiment=smoke" in commands()
    return smoke.out


def test_the_smoke_run_says_what_it_did_and_where(smoke):
    out = smoke.proc.stdout
    assert "trained:" in out and " goal, " in out and f"wrote {smoke.out}" in out


def test_the_two_set_up_commands_are_what_ci_runs():
    setup = blocks("bash")[0].strip().splitlines()
    ci = (ROOT / ".ci" / "run").read_text()
    assert len(setup) == 2 and setup[0].endswith("&& python train.py")
    assert setup[1] in ci  # the test command, exactly


@pytest.mark.parametrize("index", range(len(blocks("python", docs=True))))
def test_every_python_block_runs_as_written(index, smoke_run, tmp_path, monkeypatch):
    code = blocks("python", docs=True)[index].replace(RUN, str(smoke_run))
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README.md python block {index}", "exec"), {"__name__": "readme"})


def test_the_embedding_snippet_shows_a_normal_command_and_its_comment_on_nan_holds(smoke_run, tmp_path, monkeypatch,
                                                                                    capsys):
    """The snippet's readings give a moving vehicle's command; its comment holds: a NaN on any beam is read as an
    obstacle at 0 m (the same command as 0 m) and stops the vehicle (each from a new mission's state)."""
    import numpy as np

    code = next(b for b in blocks("python") if "ctrl.reset()" in b).replace(RUN, str(smoke_run))
    assert "NaN on any beam stops the vehicle (V = 0)" in code
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md embedding", "exec"), scope)
    ctrl, sonar, angles, speed = scope["ctrl"], scope["sonar"], np.array([12.0, -3.0]), np.array([3.2])
    assert ctrl.stateful and ctrl.reads_velocity  # what train.py writes: contract 5
    alt = scope["altitude"]
    assert not np.isnan(sonar).any() and scope["v_mps"] > 0.5  # a normal command
    ctrl.reset()
    assert np.allclose([scope["h_deg"], scope["p_deg"], scope["v_mps"]],
                       ctrl.step(sonar, angles, speed, alt, scope["velocity"]))
    for beam in range(5):
        blind, at_zero = sonar.copy(), sonar.copy()
        blind[beam], at_zero[beam] = np.nan, 0.0
        ctrl.reset()
        as_nan = ctrl.step(blind, angles, speed, alt)
        ctrl.reset()
        assert np.array_equal(as_nan, ctrl.step(at_zero, angles, speed, alt)) and as_nan[2] == 0.0, beam
    assert scope["commands"].shape == (64, 3) and scope["fleet"].state.shape == (64, 26)
    assert abs(scope["pitch"]) <= scope["max_pitch"]
    assert capsys.readouterr().out.startswith("H ")


def test_the_plain_onnxruntime_loop_flies_what_the_runtime_flies(smoke_run, tmp_path, monkeypatch, capsys):
    """The README's loop without fnn_torch feeds ``state_out`` back: its commands are OnnxController's."""
    import numpy as np

    from fnn_torch.runtime import OnnxController

    code = next(b for b in blocks("python") if "state_out" in b).replace(RUN, str(smoke_run))
    assert "fnn_torch" not in code
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "README.md plain onnxruntime", "exec"), scope)
    ctrl = OnnxController.load(smoke_run / "controller.onnx")
    for period in range(3):
        want = ctrl.step(np.array([50.0, 50.0, 30.0 - 3.0 * period, 50.0, 50.0], np.float32),
                         np.array([12.0, -3.0], np.float32), np.array([3.0], np.float32), np.array([35.0], np.float32))
    assert np.array_equal(scope["command"][0], want) and np.array_equal(scope["state"], ctrl.state)


def hydra_overrides(line: str, smoke_run: Path) -> list[str]:
    args = [a for a in shlex.split(line.replace(RUN, str(smoke_run)))[2:] if a != "-m"]
    return [a.split("=", 1)[0] + "=" + a.split("=", 1)[1].split(",")[0] if "," in a else a for a in args]


@pytest.mark.parametrize("line", [c for c in commands() if c.startswith("python train.py")])
def test_every_train_command_composes(line, smoke_run):
    """Each ``python train.py ...`` line of the README is a valid Hydra command line (a sweep's first point)."""
    overrides = [o for o in hydra_overrides(line, smoke_run) if not o.startswith("resume=")]
    overrides = [o for o in overrides if "<partition>" not in o]
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(ROOT / "configs"), version_base="1.3"):
        from fnn_torch.config import build, register

        register()
        cfg = compose("train", overrides=overrides, return_hydra_config=True)
        build(cfg)


@pytest.mark.parametrize("line", [c for c in commands() if not c.startswith("python train.py")])
def test_every_other_command_runs_or_matches_its_help(line, smoke_run, tmp_path):
    import shutil

    run_copy = shutil.copytree(smoke_run, tmp_path / "run")  # export.py writes beside the run's checkpoint
    args = shlex.split(line.replace(RUN, str(run_copy)))[1:]
    program = args[1] if args[0] == "-m" else args[0]
    cheap = program in CHEAP_MODULES or (program == "fnn_torch.evaluate" and not LONG_FLAGS & set(args))
    if cheap:
        if program in ("fnn_torch.evaluate", "fnn_torch.demo"):
            args += ["--out", str(tmp_path / "out")]
        proc = run(args, ROOT)  # as the README says: from the repository root (outputs go to tmp_path)
        assert proc.returncode == 0, f"{line}\n{proc.stderr[-3000:]}"
        assert "Traceback" not in proc.stderr
        if program in ("fnn_torch.evaluate", "fnn_torch.demo"):
            assert f"wrote {tmp_path / 'out'}" in proc.stdout  # it says where its output went
        return
    helped = run([*args[: 2 if args[0] == "-m" else 1], "--help"], ROOT)
    assert helped.returncode == 0, helped.stderr
    for flag in (a for a in args if a.startswith("-") and a != "-m"):
        assert flag in helped.stdout, f"{line}: {flag} is not an option of {program}"
