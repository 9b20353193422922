"""The second core: a job's result is the same wherever it runs, and the child never outlives the parent."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fnn_torch.background import Background


@pytest.mark.parametrize("enabled", [True, False], ids=["child", "here"])
def test_a_job_returns_its_result_from_the_arguments_as_they_were_when_submitted(enabled):
    items = [3, 1, 2]
    with Background(enabled) as background:
        assert background.enabled == enabled
        job = background.submit(sorted, items)
        items.append(0)  # after the submit: not seen by the job
        assert job.result() == [1, 2, 3]


def test_an_error_in_a_job_reaches_the_caller():
    with Background() as background, pytest.raises(ZeroDivisionError):
        background.submit(divmod, 1, 0).result()


def _alive(pid: int) -> bool:
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().split(")")[-1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_the_child_exits_when_its_parent_is_killed():
    script = ("import time\nfrom fnn_torch.background import Background\nb = Background()\n"
              "b.submit(time.sleep, 0).result()\nprint(*b._pool._processes, flush=True)\ntime.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    assert _alive(child)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 20
    while _alive(child) and time.time() < deadline:
        time.sleep(0.1)
    assert not _alive(child)


def _enabled_in_a_worker() -> bool:
    with Background() as background:
        return background.enabled


def test_inside_a_worker_of_another_pool_jobs_run_here():
    """A sweep launcher's worker (here a multiprocessing pool's) has its cores spoken for: no child of its own."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply(_enabled_in_a_worker) is False
    assert _enabled_in_a_worker() is True
