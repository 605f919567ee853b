"""Matrix-free Floquet analysis for systems with many modes.

For a finite-element workpiece reduced to many modes, the monodromy matrix of the time-domain
methods is large (2n + p m) and dense, and forming it costs O(n^3) per step. Here it is never
formed: the first-order full-discretization map (Ding et al. 2010a; see :mod:`.fdm`) is applied
to vectors in low-rank form. The cutting force couples the modes only through the p <= 2 reduced
coordinates of the relative displacement, and A0 is block diagonal in modal coordinates, so one
step costs O(n p) and the implicit term is inverted by the Sherman-Morrison-Woodbury identity on a
2p x 2p matrix. The dominant multipliers come from restarted Arnoldi iterations on this action
(Saad 2011, ch. 6), warm-started from the previous depth's dominant vector; the boundary from the
shared tracer.

References
----------
Ding, Y., Zhu, L.M., Zhang, X.J., Ding, H. (2010). A full-discretization method for prediction of
milling stability. Int. J. Mach. Tools Manuf. 50:502-509.
Saad, Y. (2011). Numerical Methods for Large Eigenvalue Problems, 2nd ed. SIAM.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError
from ..kernels import discretization, floquet
from ..results import StabilityLobes
from .dde import FloquetEngine, time_domain_lobes
from .problem import Progress, StabilityProblem

#: Arnoldi subspace: many lightly damped modes put many multipliers near the dominant one
KRYLOV_DIM = 30


class KrylovEngine(FloquetEngine):
    """First-order full-discretization map applied matrix-free in O(n p) per step."""

    averaged = False

    def __init__(self, dde, **kwargs):
        kwargs.setdefault("krylov_dim", KRYLOV_DIM)
        super().__init__(dde, **kwargs)
        M, p, nd = dde.steps, dde.p, dde.group_pitch.size
        self.Kw = np.empty((M, p, p))
        self.Kv = np.empty((M, p, p))
        self.Wdl = np.empty((M, nd, p, p))
        self.Zinv = np.empty((M, 2 * p, 2 * p))
        self.active = np.zeros(M, dtype=np.bool_)

    def prepare(self) -> None:
        d = self.dde
        Phi0, Psi = d.step_integrals(self.dt)
        n = d.n
        idx = np.arange(n)
        self.ph = np.ascontiguousarray(np.stack([
            np.stack([Phi0[idx, idx], Phi0[idx, n + idx]], axis=-1),
            np.stack([Phi0[n + idx, idx], Phi0[n + idx, n + idx]], axis=-1),
        ], axis=1))
        self.Psi = np.ascontiguousarray(Psi[:3])
        self.LPsi = np.ascontiguousarray(np.einsum("pi,jiq->jpq", d.L, self.Psi))
        self.LvPsi = np.ascontiguousarray(np.einsum("pi,jiq->jpq", d.Lv, self.Psi))

    def assemble(self, depth: float) -> None:
        d, Pc = self.cutting(depth)
        self.active[:] = d.cut_at_either_end
        st = discretization.lowrank_assemble(depth, d.Wc, Pc, d.Wd, self.LPsi, self.LvPsi,
                                             self.active, self.Kw, self.Kv, self.Wdl, self.Zinv)
        self.check_assembly(st, depth)

    def arnoldi(self, dim: int) -> int:
        d = self.dde
        return floquet.arnoldi_lowrank(self.kernel_map(), d.delays(self.active), self.v0, dim,
                                       self.tol, self.max_restarts, self._out, self._xvec)

    def kernel_map(self) -> tuple:
        """The map as the ``lowrank`` tuple of :mod:`solver.kernels.floquet`."""
        return self.ph, self.Psi, self.Kw, self.Kv, self.Wdl, self.Zinv, self.dde.Lv

    def run(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.dde
        out = np.empty(d.state_size)
        buf = np.empty((d.hist_len + d.steps, d.p))
        floquet.lowrank_apply(self.kernel_map(), d.delays(self.active),
                              np.ascontiguousarray(v, dtype=float), out, buf)
        return out, buf


def lobes_krylov(problem: StabilityProblem, omega_spindle: np.ndarray, max_depth: float,
                 options, progress: Progress | None = None) -> StabilityLobes:
    """Stability boundary by matrix-free Floquet analysis of the first-order FDM map.

    Parameters
    ----------
    problem, omega_spindle, max_depth, progress
        As in the lobe-method contract of :mod:`solver.stability` (any number of
        modes): the problem, the spindle speeds [rad/s], the largest axial depth searched [m],
        the progress callback.
    options : LobeOptions
        ``discretization``, ``axial_slices``, ``spectral_map_depths``; ``order`` must be 1.

    Returns
    -------
    StabilityLobes
    """
    if options.order != 1:
        raise InvalidInputError("order", options.order, "1 for method krylov (first-order FDM map)")
    return time_domain_lobes(
        "krylov", problem, omega_spindle, max_depth, options, progress,
        lambda dde: KrylovEngine(dde, krylov_dim=min(KRYLOV_DIM, dde.state_size)),
    )


__all__ = ["KrylovEngine", "lobes_krylov"]
