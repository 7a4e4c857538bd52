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

Ctrl-C while the pool starts.  Two ways a SIGINT was lost, ``reproduce`` running on:

- its ``KeyboardInterrupt`` is raised in whatever Python code the main thread runs next;
  during ``os.fork`` that is an at-fork handler (logging's lock release, in the parent and in
  the child), where Python prints "Exception ignored" and drops it;
- 5 of 67 runs interrupted 60..100 ms after ``reproduce``'s first line (with the first
  remedy alone) hung with no message; their stack dumps show the main thread waiting in
  ``as_completed``, the manager and feeder threads idle: a SIGINT that one of the pool's helper
  threads receives only sets CPython's flag, and the main thread, blocked in a lock without a
  timeout, never runs the handler.

So :func:`worker_pool` starts the pool (forks the workers, starts the helper threads) at once,
with SIGINT blocked in the main thread (threads created then inherit the mask: the helpers
never receive it) and a handler that only records it; forked workers inherit both until their
initializer ignores SIGINT and unblocks it.  Then the parent's handler is back, SIGINT is
unblocked, and a SIGINT that came meanwhile is raised as ``KeyboardInterrupt`` right there.
Other threads (a BLAS library's, started at import) may still take a SIGINT (1 of 100 runs
still hung so), so the parent waits with :func:`completed` instead of
:func:`concurrent.futures.as_completed`: in steps of :data:`POLL` s, after each of which the
main thread runs a handler that is due.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import signal
import threading

__all__ = ["worker_pool", "fork_context", "completed", "POLL"]

POLL = 0.1
"""s: the longest a Ctrl-C waits in :func:`completed` (module docstring)."""


def fork_context():
    """The ``fork`` multiprocessing context where the platform has it (workers start at once and
    inherit the parent's imports and caches), else ``spawn``."""
    return mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # blocked by the parent while it forked


@contextlib.contextmanager
def _sigint_held():
    """While active (main thread), SIGINT is blocked and, if it comes through another thread,
    recorded; on exit the previous handler is back, SIGINT unblocked, and one that came
    meanwhile raised as ``KeyboardInterrupt``.  Elsewhere than in the main thread (no Python
    signal handler can be set there) a no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    seen = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: seen.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending SIGINT is handled (raised) here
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
        with _sigint_held():
            # the first submit forks every worker (with fork, ProcessPoolExecutor starts them all before
            # its manager thread) and starts the manager thread, whose first task starts the feeder
            # thread: a no-op task, waited for, does all of it here
            pool.submit(int).result()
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


def completed(futures):
    """The futures as they complete, as :func:`concurrent.futures.as_completed`, but waiting in
    steps of :data:`POLL` s so that a SIGINT taken by another thread is handled (module
    docstring)."""
    pending = set(futures)
    while pending:
        done, pending = cf.wait(pending, timeout=POLL, return_when=cf.FIRST_COMPLETED)
        yield from done
