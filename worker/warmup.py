"""Compile (or load from the on-disk cache) every numba kernel once.

Run when a worker process starts and before the test suite, so that no job pays for compilation:
``python -m worker.warmup``.
"""

from __future__ import annotations

import importlib
import time

#: modules whose ``warm()`` compiles their kernels on tiny inputs
KERNEL_MODULES: tuple[str, ...] = (
    "solver.simulate.warmup",  # the time-domain kernels, driven through simulate_cut
    "solver.kernels.frequency",
    "solver.kernels.stability",
)


def warm_all() -> float:
    """Warm every kernel module; returns the seconds it took."""
    t0 = time.perf_counter()
    for name in KERNEL_MODULES:
        importlib.import_module(name).warm()
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"numba kernels warm in {warm_all():.1f} s")
