"""The local worker pool of ``fjr sweep`` and ``fjr tune``, and how they stop on Ctrl-C.

:func:`worker_pool` is a :class:`concurrent.futures.ProcessPoolExecutor` (``fork`` where there
is one, so the workers inherit the compiled kernels the parent loaded) whose workers ignore
SIGINT: a Ctrl-C at the terminal, which reaches the whole process group, interrupts only the
parent. When the body of the ``with`` block raises (``KeyboardInterrupt`` included), the pending
tasks are cancelled and the workers are terminated at once -- an ``Executor``'s own exit would
wait for every queued task. :func:`interruptible` makes SIGINT raise ``KeyboardInterrupt`` also
in a process that inherited it ignored (a background job of a script).
"""

from __future__ import annotations

import concurrent.futures as cf
from contextlib import contextmanager
import multiprocessing
import signal
from typing import Iterator

#: Seconds a terminated worker gets before it is killed.
TERMINATE_GRACE_S = 2.0


def _ignore_sigint() -> None:
    """Worker initializer: SIGINT is the parent's to handle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _nothing() -> None:
    """A task that starts the pool's workers."""


def interruptible() -> None:
    """SIGINT raises ``KeyboardInterrupt`` here (also when it was inherited ignored)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


@contextmanager
def worker_pool(workers: int) -> Iterator[cf.ProcessPoolExecutor]:
    """A started process pool of ``workers`` processes, torn down at once on an exception.

    Every worker is running when the block starts (one task submitted and awaited), so a
    parent that opens files or database connections in the block does not hand them down.

    Parameters
    ----------
    workers : int
        Number of worker processes (>= 1).

    Yields
    ------
    concurrent.futures.ProcessPoolExecutor
    """
    methods = multiprocessing.get_all_start_methods()
    ctx = multiprocessing.get_context('fork' if 'fork' in methods else 'spawn')
    before = set(multiprocessing.active_children())
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_ignore_sigint)
    try:
        pool.submit(_nothing).result()
        procs = [p for p in multiprocessing.active_children() if p not in before]
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        _stop(
            procs
            if 'procs' in locals()
            else [p for p in multiprocessing.active_children() if p not in before]
        )
        raise
    else:
        pool.shutdown(wait=True)


def _stop(procs: list[multiprocessing.process.BaseProcess]) -> None:
    """Terminate the pool's workers; kill those still alive after the grace period."""
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(TERMINATE_GRACE_S)
        if p.is_alive():
            p.kill()
            p.join(TERMINATE_GRACE_S)
