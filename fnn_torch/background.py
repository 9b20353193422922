"""A second core for work that can run beside this process's: one child process, fed jobs in order.

The jobs are deterministic (seeded flights, figures), so where one runs changes nothing but the wall time;
the caller collects the results in the order it asked for them. The child is spawned, not forked, so it
shares no state with this process (torch's threads included), and it exits when this process does, even if
this one is killed. With ``enabled=False``, or inside a worker of another pool (a sweep launcher's, whose
cores are the sweep's), each job runs here, when it is submitted.
"""

from __future__ import annotations

import copy
import multiprocessing
import os
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor


class Background:
    """``submit(fn, *args)`` -> Future: ``fn`` (a module-level function) runs in the child, or here."""

    def __init__(self, enabled: bool = True) -> None:
        self._pool = None
        if enabled and not _in_a_pool():
            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                             initializer=_watch, initargs=(os.getpid(),))

    @property
    def enabled(self) -> bool:
        return self._pool is not None

    def submit(self, fn, *args) -> Future:
        """Run ``fn(*args)``. The arguments are copied now, so the caller may change them after."""
        if self._pool is not None:
            return self._pool.submit(fn, *copy.deepcopy(args))  # the child gets them pickled, later
        return run_here(fn, *args)

    def close(self, abandon: bool = False) -> None:
        """Wait for the jobs asked for; with ``abandon`` (an error on this side) stop the child at once."""
        if self._pool is not None:
            if abandon:
                for process in list(getattr(self._pool, "_processes", {}).values()):
                    process.terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> Background:
        return self

    def __exit__(self, kind, *exc) -> None:
        self.close(abandon=kind is not None)


def run_here(fn, *args) -> Future:
    """``fn(*args)`` run now, as a done Future: its result, or its error raised by ``result()`` as a child's is."""
    done = Future()
    try:
        done.set_result(fn(*args))
    except Exception as err:
        done.set_exception(err)
    return done


def offloads(background: Background | None) -> bool:
    """Whether ``background`` (or None) runs its jobs in a child, beside this process."""
    return background is not None and background.enabled


def _in_a_pool() -> bool:
    """Whether this process is a worker of another pool: started by multiprocessing, or under a start method
    of a library's own (joblib's loky) that a spawned child could not set up."""
    method = multiprocessing.get_start_method(allow_none=True)
    return multiprocessing.parent_process() is not None or method not in (None, "fork", "spawn", "forkserver")


def _watch(parent: int) -> None:
    threading.Thread(target=_exit_with, args=(parent,), daemon=True).start()


def _exit_with(parent: int) -> None:
    while os.getppid() == parent:  # a killed parent leaves the child to another process: it is not needed then
        time.sleep(0.5)
    os._exit(0)
