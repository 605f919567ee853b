"""Compile (or load from the on-disk cache) every numba kernel once.

Run when a worker process starts and before the test suite, so that no job pays for compilation:
``python -m worker.warmup``.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import time

#: modules whose ``warm()`` compiles their kernels on tiny inputs
KERNEL_MODULES: tuple[str, ...] = (
    "solver.simulate.warmup",  # the time-domain kernels, driven through simulate_cut
    "solver.kernels.frequency",
    "solver.kernels.linalg",
    "solver.kernels.discretization",
    "solver.kernels.floquet",
)


def warm_all() -> float:
    """Warm every kernel module; returns the seconds it took."""
    t0 = time.perf_counter()
    for name in KERNEL_MODULES:
        importlib.import_module(name).warm()
    return time.perf_counter() - t0


def kernel_cache_folder(folder):
    """Where numba keeps the compiled kernels of the modules in ``folder``: under
    ``NUMBA_CACHE_DIR`` when it is set (in a subfolder numba derives from ``folder``'s path),
    else in the ``__pycache__`` beside them."""
    from pathlib import Path

    from numba.core import config
    from numba.core.caching import _CacheLocator

    folder = Path(os.path.abspath(folder))  # as numba names it: absolute, symbolic links kept
    if config.CACHE_DIR:
        return Path(config.CACHE_DIR) / _CacheLocator.get_suitable_cache_subpath(str(folder / "_.py"))
    return folder / "__pycache__"


def uncached_kernels(folder=None) -> list[str]:
    """The modules of ``solver/kernels`` that numba will compile on first use rather than load
    from its on-disk cache.

    numba names a cache index ``<module>.<function>-<first line>.py<XY>.nbi`` in its cache
    folder for the module (:func:`kernel_cache_folder`; only for kernels called from Python:
    helpers inlined in other kernels get none). A module needs compiling when it has no index at
    all, or when a kernel's index names another first line (its source moved).

    Parameters
    ----------
    folder : path, optional
        The kernels' folder; default that of :mod:`solver.kernels`.
    """
    import ast
    import sys
    from pathlib import Path

    folder = Path(folder or Path(importlib.util.find_spec("solver.kernels").origin).parent)
    cache = kernel_cache_folder(folder)
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
    out = []
    for path in sorted(folder.glob("*.py")):
        kernels = {}
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef) and any(
                    (d.id if isinstance(d, ast.Name) else getattr(getattr(d, "func", None), "id", None)) == "jit"
                    for d in node.decorator_list):
                kernels[node.name] = min(d.lineno for d in node.decorator_list)
        if not kernels:
            continue
        indexed = {}
        for index in cache.glob(f"{path.stem}.*.{tag}.nbi") if cache.is_dir() else ():
            name, _, line = index.name[len(path.stem) + 1:].removesuffix(f".{tag}.nbi").rpartition("-")
            indexed.setdefault(name, set()).add(int(line) if line.isdigit() else -1)
        moved = any(name in indexed and line not in indexed[name] for name, line in kernels.items())
        if not indexed or moved:
            out.append(path.stem)
    return out


if __name__ == "__main__":
    import sys

    if "--announce" in sys.argv[1:]:
        # `./dev serve`: say so when the kernels are compiled, not when they load from the cache
        missing = uncached_kernels()
        if missing:
            print(f"compiling the numba kernels of {', '.join(missing)} (once; later starts load them "
                  "from the cache)",
                  file=sys.stderr, flush=True)
    print(f"numba kernels warm in {warm_all():.1f} s")
