"""How a run on many processes stops (docs/metrics.md, "Stopping a batch"): the local worker processes end with the
process that started them, however it ends, and SIGINT or SIGTERM stops the run with one line and status 130 or 143.

Local workers are forked from a multiprocessing forkserver. Each worker holds the forkserver's "alive" pipe (so the
server outlives it) and its own task queue's write end (so it never reads end-of-file), so a batch killed with
SIGTERM or SIGKILL used to leave the server and its workers idle for good. Here each worker watches the batch
process itself (a pidfd: woken by the kernel when that process ends, however it ends) and exits with it; the server
and the resource tracker then see their pipes close and exit on their own.

SIGINT and SIGTERM to the batch raise ``Interrupted`` in its main thread (``stop_on_signals``); the executor ends the
episodes in flight (``process_pool`` kills its workers, ``ray_results`` cancels its tasks), a row being appended is
finished first (``signals_held``), and the command prints ``str(Interrupted)`` and exits with ``128 + signal``.
Workers never see SIGINT: a Ctrl-C goes to the whole process group, and OSQP, which installs its own SIGINT handler
during every solve, would print "Solver interrupted" in each of them.
"""

from __future__ import annotations

import os
import select
import signal
import threading
import time
from contextlib import contextmanager

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
# One BLAS thread per worker: the workers are the parallelism.
SINGLE_THREAD_ENV = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
# Imported once by the forkserver, so each worker forked from it starts in milliseconds, not in the second the
# imports take.
PRELOAD = ["occ_cosim.evaluation.batch", "occ_cosim.evaluation.runner", "occ_cosim.world.sumo_world",
           "policies.registry", "libsumo"]
POLL_S = 1.0  # how often a worker looks for its batch where the kernel has no pidfd


class Interrupted(BaseException):
    """SIGINT or SIGTERM stopped the run. A BaseException, as KeyboardInterrupt is, so that no ``except Exception``
    turns it into a failed row or a status 1. ``written`` says what is on disk (set by the loop that appends)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum
        self.written = "before any episode ran"

    @property
    def exit_status(self) -> int:
        return 128 + self.signum  # the shell's convention: 130 for SIGINT, 143 for SIGTERM

    def __str__(self) -> str:
        return f"interrupted ({signal.Signals(self.signum).name}): {self.written}; continue with --resume"


# -- in the batch process -------------------------------------------------------------------------------------------
_stop = {"held": 0, "pending": None, "stopping": False}


def _on_signal(signum, frame) -> None:
    if _stop["stopping"]:
        return  # already stopping: a second Ctrl-C must not interrupt the clean-up with a traceback
    if _stop["held"]:
        _stop["pending"] = signum
        return
    _stop["stopping"] = True
    raise Interrupted(signum)


def take_stop_signals() -> dict:
    """SIGINT and SIGTERM to ``_on_signal`` (again, after ``ray.init``: it sets a SIGTERM handler of its own in the
    driver, which prints a stack and exits); the handlers they had. Only the main thread can take signals."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.signal(s, _on_signal) for s in STOP_SIGNALS}


@contextmanager
def stop_on_signals():
    """Inside, SIGINT and SIGTERM raise ``Interrupted`` (the first of them; later ones are ignored while it stops).
    In a thread other than the main one this does nothing."""
    old = take_stop_signals()
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
        _stop.update(held=0, pending=None, stopping=False)


@contextmanager
def signals_held():
    """A stop signal that comes inside waits for the block's end: a row is appended whole or not at all."""
    _stop["held"] += 1
    try:
        yield
    finally:
        _stop["held"] -= 1
    if not _stop["held"] and _stop["pending"] is not None:
        signum, _stop["pending"], _stop["stopping"] = _stop["pending"], None, True
        raise Interrupted(signum)


@contextmanager
def process_pool(workers: int):
    """A ProcessPoolExecutor of ``workers`` processes forked from a forkserver, each ending with this process. Left by
    an exception (a stop signal, the consumer gone), it kills its workers at once instead of waiting for their
    episodes."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(PRELOAD)
    for var in SINGLE_THREAD_ENV:
        os.environ.setdefault(var, "1")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                               initargs=(os.getpid(),))
    try:
        yield pool
    except BaseException:
        # ProcessPoolExecutor has no public way to end running tasks (Python 3.14 adds kill_workers()).
        for p in list((getattr(pool, "_processes", None) or {}).values()):
            p.kill()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


# -- in each worker -------------------------------------------------------------------------------------------------
def _worker_init(batch_pid: int) -> None:
    import gc

    gc.freeze()  # the preloaded modules live as long as the worker: its collections need not walk them
    # Blocked, not only ignored: OSQP sets a handler of its own for the length of each solve.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        pidfd = os.pidfd_open(batch_pid)
    except ProcessLookupError:
        os._exit(1)  # the batch is already gone
    except (AttributeError, OSError):  # no pidfd (not Linux >= 5.3): look every POLL_S
        pidfd = None
    threading.Thread(target=_exit_with, args=(batch_pid, pidfd), daemon=True, name="exit-with-batch").start()


def _exit_with(batch_pid: int, pidfd: int | None) -> None:
    if pidfd is not None:
        select.select([pidfd], [], [])  # readable once the process has ended
    else:
        while _alive(batch_pid):
            time.sleep(POLL_S)
    os._exit(1)  # at once: nothing of an episode is written by a worker, its row goes back to the batch


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # there, as another user's
        pass
    return True
