"""Full-discretization stability lobes, first and second order.

Ding, Y., Zhu, L.M., Zhang, X.J., Ding, H. (2010a). A full-discretization method for prediction
of milling stability. Int. J. Mach. Tools Manuf. 50:502-509.
Ding, Y., Zhu, L.M., Zhang, X.J., Ding, H. (2010b). Second-order full-discretization method for
milling stability prediction. Int. J. Mach. Tools Manuf. 50:926-932.

The constant (structural) part A0 is integrated exactly; the periodic coefficients are sampled
at the grid points and interpolated linearly, the state linearly (first order) or by the
second-order Lagrange polynomial through three samples (second order), the delayed state
linearly. Exponentials depend on A0 only, so they are computed once per speed (one small
exponential per mode: A0 is block diagonal) and the depth enters the step matrices linearly.
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidInputError
from ..kernels import discretization
from ..results import StabilityLobes
from .dde import FloquetEngine, time_domain_lobes
from .problem import Progress, StabilityProblem


class FdmEngine(FloquetEngine):
    """Step matrices of the full-discretization of ``order`` 1 or 2."""

    averaged = False

    def __init__(self, dde, order: int = 1, **kwargs):
        if order not in (1, 2):
            raise InvalidInputError("order", order, "1 or 2")
        super().__init__(dde, **kwargs)
        self.order = int(order)
        self.maps.use_rp = self.order == 2

    def prepare(self) -> None:
        self.Phi0, self.Psi = self.dde.step_integrals(self.dt)

    def assemble(self, depth: float) -> None:
        d, Pc = self.cutting(depth)
        m = self.maps
        m.cut[:] = d.cut_at_either_end
        st = discretization.fdm_assemble(depth, self.Phi0, self.Psi, self.dde.L, self.dde.Lv, d.Wc,
                                         Pc, d.Wd, self.order, m.P, m.R0, m.R1, m.Rp, m.cut)
        self.check_assembly(st, depth)


def lobes_fdm(problem: StabilityProblem, omega_spindle: np.ndarray, max_depth: float, options,
              progress: Progress | None = None) -> StabilityLobes:
    """Stability boundary by the full-discretization method.

    Parameters
    ----------
    problem, omega_spindle, max_depth, progress
        As in the lobe-method contract of :mod:`solver.stability`: the problem, the
        spindle speeds [rad/s], the largest axial depth searched [m], the progress callback.
    options : LobeOptions
        ``discretization``, ``order`` (1 or 2), ``axial_slices``, ``spectral_map_depths``.

    Returns
    -------
    StabilityLobes
    """
    return time_domain_lobes("fdm", problem, omega_spindle, max_depth, options, progress,
                             lambda dde: FdmEngine(dde, order=options.order))
