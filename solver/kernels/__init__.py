"""numba kernels: the only place in millstab with ``@njit``.

Every kernel is decorated with :func:`solver.kernels._jit.jit` so that compilation is
cached on disk (``cache=True``) and happens once per machine, not once per process.

Modules: :mod:`.linalg` (dense linear algebra), :mod:`.discretization` (the step matrices of
SDM and FDM), :mod:`.floquet` (the one-period map and its dominant multiplier), :mod:`.frequency`
(the frequency-domain methods), :mod:`.simulate` (the time-domain simulation); status codes in
:mod:`.status`.

numba checks a cached kernel against its own source file only: a kernel of
:mod:`.discretization` or :mod:`.floquet` keeps the compiled code of the :mod:`.linalg` kernels
it calls. After editing a module that others call, delete ``solver/kernels/__pycache__`` (or
touch the calling modules) so that they are compiled again.
"""
