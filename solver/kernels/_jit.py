"""The one JIT decorator of the project."""

from __future__ import annotations

import numba

#: Options shared by every kernel: compiled once and cached on disk, no Python objects.
JIT_OPTIONS = dict(cache=True, nogil=True, fastmath=False)


def jit(*args, **kwargs):
    """Decorate a kernel with the project's numba options (``cache=True``, ``nogil=True``).

    Usable bare (``@jit``) or with a signature / extra options (``@jit("f8(f8)")``).
    """
    options = {**JIT_OPTIONS, **kwargs}
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return numba.njit(**options)(args[0])
    return numba.njit(*args, **options)
