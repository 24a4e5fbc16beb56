"""Executors for the Monte Carlo commands: a local process pool, or a
dask.distributed scheduler, and how many workers an executor has (the
chunking follows it, not the local cores)."""

from __future__ import annotations

import os
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager

from planck_bayes.errors import InputError

__all__ = ["executor_workers", "open_executor", "process_pool"]


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes that end with their parent: on Linux
    each asks the kernel for SIGTERM when its parent dies, so a parent
    killed with SIGKILL leaves no worker computing on."""
    return ProcessPoolExecutor(max_workers=workers, initializer=_end_with_parent,
                               initargs=(os.getpid(),))


def _end_with_parent(parent: int) -> None:
    import signal

    # a forked worker inherits the command line's handlers: SIGTERM and Ctrl-C
    # end it as they end any process (the parent handles its own)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown ends the workers
        return
    if os.getppid() != parent:  # the parent died before the request was made
        os._exit(1)


def executor_workers(executor: Executor | None, default: int | None = None) -> int:
    """The number of workers of ``executor``: a process or thread pool's
    ``max_workers``, a dask.distributed executor's total threads, an
    mpi4py.futures pool's ``num_workers``; ``default`` (or the local cores)
    when there is no executor or it does not say."""
    if executor is not None:
        client = getattr(executor, "_client", None)
        if client is not None:  # dask.distributed ClientExecutor
            try:
                return max(1, sum(client.nthreads().values()))
            except Exception:
                pass
        for attr in ("num_workers", "_max_workers"):
            n = getattr(executor, attr, None)
            if isinstance(n, int) and n > 0:
                return n
    return int(default or os.cpu_count() or 1)


@contextmanager
def open_executor(*, workers: int | None = None, scheduler: str | None = None,
                  timeout: float = 5.0):
    """A process pool of ``workers``, or the executor of the dask.distributed
    scheduler at ``scheduler`` (e.g. ``tcp://host:8786``).

    Raises
    ------
    InputError
        ``workers`` below 1, or a scheduler that cannot be reached within
        ``timeout`` seconds (or dask.distributed missing).
    """
    if workers is not None and workers < 1:
        raise InputError("--workers", workers, "must be at least 1")
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise InputError("--scheduler", scheduler, "needs dask.distributed installed") from None
        try:
            client = Client(scheduler, timeout=timeout)
        except Exception as exc:  # OSError, TimeoutError, ValueError of a bad address
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError("--scheduler", scheduler, f"cannot connect: {reason}") from None
        try:
            yield client.get_executor()
        finally:
            client.close()
        return
    pool = process_pool(workers or os.cpu_count() or 1)
    try:
        yield pool
    finally:
        pool.shutdown(cancel_futures=True)
