"""`./dev serve` announces a compilation only when numba has no cache for the kernels."""

from __future__ import annotations

import sys

from worker.warmup import uncached_kernels

TAG = f"py{sys.version_info[0]}{sys.version_info[1]}"


def test_a_kernel_module_without_cache_index_is_reported(tmp_path):
    (tmp_path / "k.py").write_text("from ._jit import jit\n\n@jit\ndef f(x):\n    return x\n")
    (tmp_path / "plain.py").write_text("def g():\n    return 1\n")
    assert uncached_kernels(tmp_path) == ["k"]
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    (cache / f"k.f-3.{TAG}.nbi").touch()
    assert uncached_kernels(tmp_path) == []
    # the source moved: the index names the old first line
    (tmp_path / "k.py").write_text("from ._jit import jit\n\n\n@jit\ndef f(x):\n    return x\n")
    assert uncached_kernels(tmp_path) == ["k"]


def test_the_installed_kernels_are_cached_after_the_warm_up():
    # the suite runs after `python -m worker.warmup`
    assert uncached_kernels() == []
