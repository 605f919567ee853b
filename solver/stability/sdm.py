"""Semi-discretization (first-order, "updated" SDM) stability lobes.

Insperger, T., Stepan, G. (2004). Updated semi-discretization method for periodic
delay-differential equations with discrete delay. Int. J. Numer. Meth. Engng 61:117-141.

On each of the ``discretization`` steps of a tooth period the periodic coefficients are replaced
by their exact means over the step (closed-form integrals of the tooth pass function), the delayed
state by the linear interpolation of its samples, and the resulting linear ODE is solved exactly
(eqs. 17-24 of the paper). The monodromy map is never formed: its dominant multiplier comes from
Arnoldi on its action (:class:`~solver.stability.dde.FloquetEngine`), and the critical
depth per speed from the boundary tracer (:mod:`~solver.stability.tracer`).
"""

from __future__ import annotations

import numpy as np

from ..kernels import discretization, linalg
from ..results import StabilityLobes
from .dde import FloquetEngine, time_domain_lobes
from .problem import Progress, StabilityProblem


class SdmEngine(FloquetEngine):
    """Step matrices of the first-order semi-discretization (one exponential per cutting step)."""

    averaged = True

    def prepare(self) -> None:
        self.P0 = np.empty_like(self.dde.A0)
        linalg.expm(self.dde.A0 * self.dt, self.P0)

    def assemble(self, depth: float) -> None:
        d, Pc = self.cutting(depth)
        m = self.maps
        m.cut[:] = d.cut
        discretization.sdm_assemble(depth, self.dde.A0, self.dde.E, self.dde.L, self.dde.Lv, d.Wc,
                                    Pc, d.Wd, m.cut, self.dt, self.P0, m.P, m.R0, m.R1)


def lobes_sdm(problem: StabilityProblem, omega_spindle: np.ndarray, max_depth: float, options,
              progress: Progress | None = None) -> StabilityLobes:
    """Stability boundary by the first-order semi-discretization.

    Parameters
    ----------
    problem, omega_spindle, max_depth, progress
        As in the lobe-method contract of :mod:`solver.stability`: the problem, the
        spindle speeds [rad/s], the largest axial depth searched [m], the progress callback
        (called with the fraction done between speeds; may raise ``Cancelled``).
    options : LobeOptions
        ``discretization`` (steps per tooth period), ``axial_slices``, ``spectral_map_depths``.

    Returns
    -------
    StabilityLobes
    """
    return time_domain_lobes("sdm", problem, omega_spindle, max_depth, options, progress,
                             SdmEngine)
