"""numba kernels: the only place in millstab with ``@njit``.

Every kernel is decorated with :func:`solver.kernels._jit.jit` so that compilation is
cached on disk (``cache=True``) and happens once per machine, not once per process.
"""
