"""Start-up of a worker process: one BLAS/numba thread, numba kernels compiled once and warmed."""

from __future__ import annotations

import os
from pathlib import Path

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


class StartupError(Exception):
    """A process of the service cannot start; the message says why and what to change."""


def _writable(folder: Path) -> str | None:
    """None if files can be created in ``folder`` (made if missing), else the reason."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".millstab-probe-"):
            pass
    except OSError as exc:
        return f"{type(exc).__name__}: {exc.strerror or exc}"
    return None


def kernel_cache_dir() -> Path:
    """Where numba keeps the compiled kernels: ``NUMBA_CACHE_DIR``, else ``__pycache__`` next to
    the kernel sources."""
    configured = os.environ.get("NUMBA_CACHE_DIR")
    if configured:
        return Path(configured)
    import importlib.util

    origin = importlib.util.find_spec("solver.kernels").origin
    return Path(origin).parent / "__pycache__"


def check_folders(data_dir: Path | None) -> None:
    """Fail early, with a clear message, when the data folder (``MILLSTAB_DATA_DIR``; None: not
    used by this process) or the compiled-kernel cache is not writable: otherwise every worker
    would recompile the kernels at each start, or the job store could not be opened.

    Raises
    ------
    StartupError
        Naming the folder, the reason and the setting to change.
    """
    if data_dir is not None:
        why = _writable(Path(data_dir))
        if why:
            raise StartupError(f"MILLSTAB_DATA_DIR {data_dir}: cannot write there ({why}); "
                               "expected a writable folder")
    cache = kernel_cache_dir()
    why = _writable(cache)
    if why:
        raise StartupError(f"compiled-kernel cache {cache}: cannot write there ({why}); set NUMBA_CACHE_DIR "
                           "to a writable folder shared by the worker processes of this machine")
