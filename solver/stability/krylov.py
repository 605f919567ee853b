"""Matrix-free Floquet analysis for systems with many modes.

For a finite-element workpiece reduced to many modes, the monodromy matrix of the time-domain
methods is large (2n + p m) and dense, and forming it costs O(n^3) per step. Here it is never
formed: the full-discretization map of the first or the second order (Ding et al. 2010a, 2010b;
the map of :mod:`.fdm`) is applied to vectors in low-rank form. The cutting force couples the
modes only through the p <= 2 reduced coordinates of the relative displacement, and A0 is block
diagonal in modal coordinates, so one step costs O(n p) and the implicit term is inverted by the
Sherman-Morrison-Woodbury identity on a 2p x 2p matrix. The dominant multipliers come from
restarted Arnoldi iterations on this action (Saad 2011, ch. 6), warm-started from the previous
depth's dominant vector; the boundary from the shared tracer.

References
----------
Ding, Y., Zhu, L.M., Zhang, X.J., Ding, H. (2010a). A full-discretization method for prediction
of milling stability. Int. J. Mach. Tools Manuf. 50:502-509.
Ding, Y., Zhu, L.M., Zhang, X.J., Ding, H. (2010b). Second-order full-discretization method for
milling stability prediction. Int. J. Mach. Tools Manuf. 50:926-932.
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
    """The full-discretization map of ``order`` 1 or 2 applied matrix-free in O(n p) per step."""

    averaged = False

    def __init__(self, dde, order: int = 1, **kwargs):
        if order not in (1, 2):
            raise InvalidInputError("order", order, "1 or 2")
        kwargs.setdefault("krylov_dim", KRYLOV_DIM)
        super().__init__(dde, **kwargs)
        self.order = int(order)
        M, p, nd = dde.steps, dde.p, dde.group_pitch.size
        nq = 3 if self.order == 1 else 4  # powers of s/dt in the step's cutting input
        self.Ex = np.zeros((M, nq, p, 2 * p))
        self.G = np.zeros((M, nq, p, 2 * p))
        self.Em = np.zeros((M, nq, p, p))
        self.D0 = np.zeros((M, nd, nq, p, p))
        self.D1 = np.zeros((M, nd, nq, p, p))
        self.Z = np.zeros((M, 2 * p, 2 * p))
        self.active = np.zeros(M, dtype=np.bool_)
        n = dde.n
        self.Lq = np.ascontiguousarray(dde.L[:, :n])
        self.Lvv = np.ascontiguousarray(dde.Lv[:, n:])

    def prepare(self) -> None:
        d = self.dde
        Phi0, Psi = d.step_integrals(self.dt)
        n, p = d.n, d.p
        nq = self.Ex.shape[1]
        idx = np.arange(n)
        # per mode j, the 2 x 2 block of entries (j, n + j), laid out along the modes
        self.ph = np.ascontiguousarray(np.stack([
            Phi0[idx, idx], Phi0[idx, n + idx], Phi0[n + idx, idx], Phi0[n + idx, n + idx]]))
        Psi = Psi[:nq]
        self.PsQ = np.ascontiguousarray(Psi[:, :n, :].transpose(0, 2, 1).reshape(nq * p, n))
        self.PsV = np.ascontiguousarray(Psi[:, n:, :].transpose(0, 2, 1).reshape(nq * p, n))
        LL = np.vstack([d.L, d.Lv])  # (2p, 2n)
        LPhi = LL @ Phi0
        self.R4 = np.ascontiguousarray(np.stack([LPhi[:, :n], LPhi[:, n:]], axis=1))
        self.LLPsi = np.ascontiguousarray(np.einsum("ri,qil->qrl", LL, Psi))

    def assemble(self, depth: float) -> None:
        d, Pc = self.cutting(depth)
        self.active[:] = d.cut_at_either_end
        st = discretization.lowrank_assemble(depth, d.Wc, Pc, d.Wd, self.LLPsi, self.active, self.order,
                                             self.Ex, self.Em, self.D0, self.D1, self.G, self.Z)
        self.check_assembly(st, depth)

    def kernel_map(self) -> tuple:
        """The map as the ``lowrank`` tuple of :mod:`solver.kernels.floquet`."""
        return (self.ph, self.PsQ, self.PsV, self.R4, self.Lq, self.Lvv, self.LLPsi, self.Ex, self.Em,
                self.D0, self.D1, self.G, self.Z)

    def arnoldi(self, dim: int) -> int:
        return floquet.arnoldi_lowrank(self.kernel_map(), self.dde.delays(self.active), self.v0, dim,
                                       self.tol, self.max_restarts, self._out, self._xvec)

    def run(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        d = self.dde
        out = np.empty(d.state_size)
        buf = np.empty((d.hist_len + d.steps, d.p))
        floquet.lowrank_apply(self.kernel_map(), d.delays(self.active),
                              np.ascontiguousarray(v, dtype=float), out, buf)
        return out, buf


def lobes_krylov(problem: StabilityProblem, omega_spindle: np.ndarray, max_depth: float,
                 options, progress: Progress | None = None) -> StabilityLobes:
    """Stability boundary by matrix-free Floquet analysis of the FDM map (first or second order).

    Parameters
    ----------
    problem, omega_spindle, max_depth, progress
        As in the lobe-method contract of :mod:`solver.stability` (any number of
        modes): the problem, the spindle speeds [rad/s], the largest axial depth searched [m],
        the progress callback.
    options : LobeOptions
        ``discretization``, ``order`` (1 or 2: the map of ``fdm`` of that order),
        ``axial_slices``, ``spectral_map_depths``.

    Returns
    -------
    StabilityLobes
    """
    if options.order not in (1, 2):
        raise InvalidInputError("order", options.order, "1 or 2 for method krylov")
    return time_domain_lobes(
        "krylov", problem, omega_spindle, max_depth, options, progress,
        lambda dde: KrylovEngine(dde, order=options.order, krylov_dim=min(KRYLOV_DIM, dde.state_size)),
    )


__all__ = ["KrylovEngine", "lobes_krylov"]
