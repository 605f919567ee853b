"""`./dev serve` announces a compilation only when numba has no cache for the kernels."""

from __future__ import annotations

import sys

from worker.warmup import kernel_cache_folder, uncached_kernels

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


def test_the_index_is_looked_for_under_numba_cache_dir_when_it_is_set(tmp_path, monkeypatch):
    from numba.core import config

    kernels = tmp_path / "kernels"
    kernels.mkdir()
    (kernels / "k.py").write_text("from ._jit import jit\n\n@jit\ndef f(x):\n    return x\n")
    (kernels / "__pycache__").mkdir()
    (kernels / "__pycache__" / f"k.f-3.{TAG}.nbi").touch()  # left from a run without the setting
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path / "numba-cache"))
    folder = kernel_cache_folder(kernels)
    assert folder.parent == tmp_path / "numba-cache" and folder.name.startswith("kernels_")
    assert uncached_kernels(kernels) == ["k"]
    folder.mkdir(parents=True)
    (folder / f"k.f-3.{TAG}.nbi").touch()
    assert uncached_kernels(kernels) == []


def test_the_installed_kernels_are_cached_after_the_warm_up():
    # the suite runs after `python -m worker.warmup`
    assert uncached_kernels() == []
