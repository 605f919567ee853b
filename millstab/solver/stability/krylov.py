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

import math
import time

import numpy as np

from ..errors import ConvergenceError, InvalidInputError
from ..kernels import stability as kern
from ..results import StabilityLobes
from .dde import FloquetEngine, build_dde
from .problem import Progress, StabilityProblem
from .sdm import time_domain_lobes
from .tracer import Multiplier, check_speeds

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
        if self._fixed is not None:
            self._Pc = d.damping_matrix(self._fixed, self.omega)

    def assemble(self, depth: float) -> None:
        d = self.directional(depth)
        Pc = self._Pc if self._fixed is not None else self.dde.damping_matrix(d, self.omega)
        self.active[:] = d.cut | np.roll(d.cut, -1)
        st = kern.lowrank_assemble(depth, d.Wc, Pc, d.Wd, self.LPsi, self.LvPsi, self.active,
                                   self.Kw, self.Kv, self.Wdl, self.Zinv)
        self.check_assembly(st, depth)

    def multiplier(self, depth: float) -> Multiplier:
        self.assemble(float(depth))
        d = self.dde
        st = kern.arnoldi_lowrank(
            self.ph, self.Psi, self.Kw, self.Kv, self.Wdl, self.Zinv, self.active, d.kdel, d.fdel,
            d.L, d.Lv, d.hist_len, self.v0, self.krylov_dim, self.tol, self.max_restarts,
            self._out, self._xvec,
        )
        if st == kern.OVERFLOW:
            return Multiplier(math.inf, complex(math.inf, 0.0), self._xvec.copy())
        # an estimate short of the tolerance is kept if its residual still bounds the error of
        # rho well below the tracer's accuracy; beyond that the result would be a guess
        if st == kern.QR_FAILED or not np.isfinite(self._out[0]) or self._out[3] > 1e-5:
            raise ConvergenceError(
                f"the eigenvalues of the monodromy map did not converge at depth {depth:g} m, "
                f"speed {self.omega:g} rad/s"
            )
        return Multiplier(float(self._out[0]), complex(self._out[1], self._out[2]), self._xvec.copy())

    def record(self, v: np.ndarray) -> np.ndarray:
        d = self.dde
        out = np.empty(d.state_size)
        buf = np.empty((d.hist_len + d.steps, d.p))
        kern.lowrank_apply(self.ph, self.Psi, self.Kw, self.Kv, self.Wdl, self.Zinv, self.active,
                           d.kdel, d.fdel, d.L, d.Lv, d.hist_len, np.ascontiguousarray(v), out, buf)
        return buf[d.hist_len:].copy()

    def apply(self, v: np.ndarray) -> np.ndarray:
        """The one-period map applied to a state vector (for checks)."""
        d = self.dde
        out = np.empty(d.state_size)
        buf = np.empty((d.hist_len + d.steps, d.p))
        kern.lowrank_apply(self.ph, self.Psi, self.Kw, self.Kv, self.Wdl, self.Zinv, self.active,
                           d.kdel, d.fdel, d.L, d.Lv, d.hist_len,
                           np.ascontiguousarray(v, dtype=float), out, buf)
        return out


def lobes_krylov(
    problem: StabilityProblem,
    omega_spindle: np.ndarray,
    max_depth: float,
    options,
    progress: Progress | None = None,
) -> StabilityLobes:
    """Stability boundary by matrix-free Floquet analysis of the first-order FDM map.

    Parameters
    ----------
    problem : StabilityProblem
        Modes (any number), flutes, immersion, cutting coefficients.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    max_depth : float
        Largest axial depth searched [m].
    options : LobeOptions
        ``discretization``, ``axial_slices``, ``spectral_map_depths``; ``order`` must be 1.
    progress : callable, optional
        Called with the fraction done between speeds; may raise ``Cancelled``.

    Returns
    -------
    StabilityLobes
    """
    t0 = time.perf_counter()
    if options.order != 1:
        raise InvalidInputError("order", options.order, "1 for method krylov (first-order FDM map)")
    omega = check_speeds(omega_spindle, max_depth)
    dde = build_dde(problem, options.discretization, options.axial_slices, max_depth)
    engine = KrylovEngine(dde, krylov_dim=min(KRYLOV_DIM, dde.state_size))
    return time_domain_lobes("krylov", engine, omega, max_depth, options.spectral_map_depths,
                             progress, t0)


__all__ = ["KrylovEngine", "lobes_krylov"]
