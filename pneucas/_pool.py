"""A process pool that stops at once on Ctrl-C (or any error) instead of finishing its queue.

:class:`concurrent.futures.ProcessPoolExecutor` on its own, interrupted, lets every worker run
its current and already-queued tasks to the end (``reproduce`` took 11 s to stop), and a worker
hit by the terminal's SIGINT while idle prints its own traceback.  :func:`worker_pool` gives
workers that ignore SIGINT (the parent alone handles Ctrl-C) and, when the ``with`` block exits
with an exception, cancels what has not started and terminates the workers::

    with worker_pool(2, fork_context()) as pool:
        futures = [pool.submit(work, item) for item in items]
        for fut in cf.as_completed(futures):
            ...

Ctrl-C while the workers are forked.  A SIGINT's ``KeyboardInterrupt`` is raised in whatever
Python code the main thread runs next; during ``os.fork`` that is an at-fork handler (logging's
lock release, in the parent and in the child), where Python prints "Exception ignored" and
drops it: the parent ran on as if never interrupted (``reproduce`` to its end, the Ctrl-C
lost), and a child hit before its initializer died.  So the workers are forked inside
:func:`worker_pool`, eagerly, under a SIGINT handler that only records the signal; the
children inherit that handler until their initializer ignores SIGINT, and the parent, with its
own handler back, raises the recorded ``KeyboardInterrupt`` as soon as the forks are done.
With the ``spawn`` start method (no ``fork`` on the platform) a worker is a new interpreter and
a SIGINT during its start-up still reaches it.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import signal
import threading

__all__ = ["worker_pool", "fork_context"]


def fork_context():
    """The ``fork`` multiprocessing context where the platform has it (workers start at once and
    inherit the parent's imports and caches), else ``spawn``."""
    return mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _sigint_deferred():
    """While active (main thread), SIGINT is recorded instead of raised; on exit the previous
    handler is back and a recorded SIGINT is raised as ``KeyboardInterrupt``.  Elsewhere than in
    the main thread (no Python signal handler can be set there) a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    seen = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if seen:
        raise KeyboardInterrupt


@contextlib.contextmanager
def worker_pool(max_workers: int | None, mp_context=None):
    """A :class:`~concurrent.futures.ProcessPoolExecutor` of ``max_workers`` processes (None:
    one per core) whose workers ignore SIGINT, are started before the block runs (see the
    module docstring) and are terminated if the block raises (KeyboardInterrupt included); a
    normal exit waits as usual."""
    pool = cf.ProcessPoolExecutor(max_workers=max_workers, mp_context=mp_context, initializer=_ignore_sigint)
    try:
        with _sigint_deferred():
            # with fork, the first submit forks every worker (ProcessPoolExecutor starts them all before
            # its manager thread); a no-op task does it here, under the deferred handler
            pool.submit(int)
        yield pool
    except BaseException:
        # no public API before Python 3.14 (terminate_workers); _processes maps pid -> Process
        processes = list((getattr(pool, "_processes", None) or {}).values())
        for proc in processes:
            proc.terminate()
        for proc in processes:
            proc.join(timeout=5)
        # then wait for the executor's manager thread (it sees the dead workers and quits at once):
        # left running, it could start a worker late, and its wake-up pipe, closed under it at
        # interpreter exit, printed "Exception ignored ... Bad file descriptor" after Ctrl-C
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
