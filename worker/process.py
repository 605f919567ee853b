"""Start-up of a worker process: one BLAS/numba thread, numba kernels compiled once and warmed."""

from __future__ import annotations

import os

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


def single_thread_env() -> None:
    """One BLAS and numba thread per process: several worker processes share the cores, and
    threaded BLAS is many times slower on the small matrices of the stability methods. Must run
    before numpy is imported to take effect on the BLAS pool."""
    for var in _THREAD_VARS:
        os.environ.setdefault(var, "1")


def init_process() -> float:
    """Prepare this process to run jobs; returns the seconds the kernel warm-up took."""
    single_thread_env()
    try:
        import numba

        numba.set_num_threads(1)
    except (ImportError, ValueError):  # numba without a threading layer: it runs single-threaded anyway
        from .logs import get_logger, log_event

        log_event(get_logger("worker"), "numba.threads_unset", 10, exc_info=True)
    from .warmup import warm_all

    return warm_all()
