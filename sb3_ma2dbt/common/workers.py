"""Worker processes that end with the process that started them.

The grid runner (``python -m sb3_ma2dbt.experiments run``) and the learning benchmarks train their runs in a
``ProcessPoolExecutor`` of ``spawn`` workers. When only the parent is killed (``kill -9 PID``, the OOM killer, a
closed terminal's SIGHUP to the leader alone), its workers used to go on training as orphans: they held the CPUs,
and a resumed command trained the same runs beside them, both writing the same checkpoints. Every worker of
:func:`worker_pool` watches its parent and exits as soon as the parent is gone; what it had written is whole
(every result and checkpoint is written atomically), so the rerun resumes from it.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.pool
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor

__all__ = ["exit_with_parent", "pool", "worker_pool"]


def exit_with_parent(parent_pid: int, interval: float = 0.5) -> None:
    """Start a daemon thread that ends this process (``os._exit(1)``) once ``parent_pid`` is no longer its parent.

    A process whose parent dies is re-parented (to init or a subreaper), so ``os.getppid()`` changes; polling it
    is portable, unlike Linux's ``PR_SET_PDEATHSIG``, which fires when the parent *thread* that started the child
    exits (``ProcessPoolExecutor`` may start workers from its manager thread).

    :param parent_pid: the pid of the process that started this one
    :param interval: seconds between checks
    """

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(interval)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` of ``workers`` ``spawn`` processes that exit when this process dies.

    :param workers: the number of worker processes
    :return: the executor (use it as a context manager)
    """
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=exit_with_parent,
        initargs=(os.getpid(),),
    )


def pool(workers: int) -> multiprocessing.pool.Pool:
    """A ``multiprocessing`` ``Pool`` of ``workers`` ``spawn`` processes that exit when this process dies.

    :param workers: the number of worker processes
    :return: the pool (use it as a context manager)
    """
    return multiprocessing.get_context("spawn").Pool(workers, initializer=exit_with_parent, initargs=(os.getpid(),))
