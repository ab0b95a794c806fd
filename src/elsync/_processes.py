"""Forked helper processes: the study's (its files, figures, compiles and findings) and a run's
figures. Light on purpose: ``elsync run`` forks its drawing process before it imports anything
the run needs."""

from __future__ import annotations

import gc
import os
import signal
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor


def ignore_interrupts(parent: int | None = None, then: Callable[[], None] | None = None) -> None:
    """For the study's helper processes: an interrupt is the main process's to report; their
    output straight to the terminal (a progress bar's stream proxy, whose lock a fork may have
    copied held, is the main process's); on Linux, ended with ``parent`` (a killed study's
    helpers would otherwise live on, each holding a copy of its memory); then ``then()``. The
    objects it inherits are frozen (``gc.freeze``, which moves whole lists, touching none): no
    garbage collection of the helper scans them again."""
    gc.freeze()  # (what it inherits is no collection's here: a full one of a study's helper took 0.25 s)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    if parent is not None and sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        else:
            if os.getppid() != parent:  # (it died before the call)
                os._exit(1)
    if then is not None:
        then()


def helper_pool(workers: int = 2, then: Callable[[], None] | None = None) -> ProcessPoolExecutor:
    """``workers`` forked helper processes that leave an interrupt to the main process (the
    study's files, figures and compiles; a run's figures), each calling ``then()`` first (its
    imports, say: the processes start at the first task submitted). Raises ValueError where there
    is no fork."""
    import multiprocessing as mp

    return ProcessPoolExecutor(workers, mp_context=mp.get_context("fork"), initializer=ignore_interrupts,
                               initargs=(os.getpid(), then))


def cores() -> int:
    """The cores this process may run on (its affinity, where the platform says it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def stop_processes(pool: ProcessPoolExecutor) -> None:
    """``pool``'s processes ended now, busy or not: their tasks are lost (the results they write
    are atomic: none half-written) and every future not done fails with ``BrokenProcessPool``,
    which ends a wait on them (the futures ``shutdown(cancel_futures=True)`` cancels are never
    done for ``concurrent.futures.wait``: a thread waiting on them waits for ever)."""
    if hasattr(pool, "terminate_workers"):  # (Python 3.14)
        pool.terminate_workers()
        return
    for process in list((getattr(pool, "_processes", None) or {}).values()):  # (no public way before it)
        process.terminate()
