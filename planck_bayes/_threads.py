"""The BLAS thread count of the numerical core, set explicitly.

OpenBLAS splits a reduction among its threads, so the same product can
differ in its last bits between one thread and two; a record computed in
a worker with another count than the parent's is then not the same bytes.
Every entry to the numerical core that a worker or the command line runs
(a validation or Monte Carlo chunk, :func:`~planck_bayes.bayes.job.build_posterior`,
:func:`~planck_bayes.bayes.job.sample_posterior`, every command) runs under
:func:`fixed_blas_threads`: the same count everywhere, whatever the
machine's environment says (``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``)
and whatever a dask or MPI worker was started with.

The count is 1, or ``PLANCK_BAYES_BLAS_THREADS`` where the user sets it
(the parent reads it, and passes it to its workers with their tasks, so a
worker on another host uses the parent's count). The core's matrices are
small (tens to a few hundred parameters), so one thread per process loses
little, and the Monte Carlo commands already run one process per core.

What a fixed count cannot make equal are two CPUs' kernels (AVX2 and
AVX-512 sum in another order): records made on different machines agree
to rounding, not to the bit (README, "Reproducibility").
"""

from __future__ import annotations

import ctypes
import functools
import os
import threading
from contextlib import contextmanager

__all__ = ["BLAS_THREADS_ENV", "blas_threads", "blas_thread_counts", "fixed_blas_threads",
           "with_fixed_blas_threads"]

BLAS_THREADS_ENV = "PLANCK_BAYES_BLAS_THREADS"

_controller = None
_lock = threading.Lock()
_open: list[int] = []  # the counts of the blocks of fixed_blas_threads open, in any thread
_saved: list[int] = []


def blas_threads() -> int:
    """The count the numerical core runs with: ``PLANCK_BAYES_BLAS_THREADS``,
    default 1.

    Raises
    ------
    InputError
        The variable set to anything but a positive integer.
    """
    value = os.environ.get(BLAS_THREADS_ENV, "").strip()
    if not value:
        return 1
    try:
        n = int(value)
    except ValueError:
        n = 0
    if n < 1:
        from planck_bayes.errors import InputError

        raise InputError(BLAS_THREADS_ENV, value, "must be a positive integer")
    return n


def _blas():
    """The BLAS libraries loaded (numpy's and scipy's), found by
    threadpoolctl once both have loaded, as (name, get, set) of each."""
    global _controller
    if _controller is None:
        import numpy  # noqa: F401  (both BLAS libraries loaded before the look-up)
        import scipy.linalg  # noqa: F401
        from threadpoolctl import ThreadpoolController

        _controller = [_library(lib) for lib in
                       ThreadpoolController().select(user_api="blas").lib_controllers]
    return _controller


def _library(lib):
    """A BLAS library's thread-count getter and setter. OpenBLAS is called
    directly: threadpoolctl lets only the first Python thread that set
    OpenBLAS's count change it again, and a Monte Carlo task runs in a
    worker's thread (dask's), so its count would be ignored silently."""
    if lib.internal_api == "openblas" and getattr(lib, "threading_layer", "") != "openmp":
        dll = ctypes.CDLL(lib.filepath)
        get = set_ = None
        for prefix in ("", "scipy_"):
            for suffix in ("", "64_"):
                get = get or getattr(dll, f"{prefix}openblas_get_num_threads{suffix}", None)
                set_ = set_ or getattr(dll, f"{prefix}openblas_set_num_threads{suffix}", None)
        if get is not None and set_ is not None:
            get.restype = ctypes.c_int
            set_.argtypes = [ctypes.c_int]
            return lib.filepath, get, set_
    return lib.filepath, lib.get_num_threads, lib.set_num_threads


def blas_thread_counts() -> list[int]:
    """The thread count of each BLAS library loaded, now."""
    return [int(get()) for _, get, _ in _blas()]


@contextmanager
def fixed_blas_threads(n: int | None = None):
    """Run the enclosed code with every BLAS library at ``n`` threads
    (default :func:`blas_threads`); the counts of before are restored when
    the last of the (nested, or concurrent in threads) blocks ends."""
    global _saved
    n = blas_threads() if n is None else int(n)
    ctl = _blas()
    with _lock:
        if not _open:
            _saved = blas_thread_counts()
        _open.append(n)
        _set(ctl, [n] * len(ctl))
    try:
        yield
    finally:
        with _lock:
            _open.remove(n)
            _set(ctl, [_open[-1]] * len(ctl) if _open else _saved)


def _set(ctl, counts):
    for (name, get, set_), n in zip(ctl, counts):
        if int(get()) != n:
            set_(n)
            if int(get()) != n:
                from planck_bayes.errors import PlanckBayesError

                raise PlanckBayesError(f"the BLAS library {name} would not take {n} threads "
                                       f"(it runs {int(get())})")


def with_fixed_blas_threads(func):
    """``func`` run under :func:`fixed_blas_threads`."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with fixed_blas_threads():
            return func(*args, **kwargs)

    return wrapper
