"""Semi-discretization (first-order, "updated" SDM) stability lobes.

Insperger, T., Stepan, G. (2004). Updated semi-discretization method for periodic
delay-differential equations with discrete delay. Int. J. Numer. Meth. Engng 61:117-141.

On each of the ``discretization`` steps of a tooth period the periodic coefficients are replaced
by their exact means over the step (closed-form integrals of the tooth pass function), the delayed
state by the linear interpolation of its samples, and the resulting linear ODE is solved exactly
(eqs. 17-24 of the paper). The monodromy map is never formed: its dominant multiplier comes from
Arnoldi on its action (:class:`~millstab.solver.stability.dde.FloquetEngine`), and the critical
depth per speed from the boundary tracer (:mod:`~millstab.solver.stability.tracer`).
"""

from __future__ import annotations

import time

import numpy as np

from ..kernels import stability as kern
from ..results import StabilityLobes
from .dde import FloquetEngine, build_dde
from .problem import Progress, StabilityProblem
from .tracer import check_speeds, spectral_map, trace_boundary


class SdmEngine(FloquetEngine):
    """Step matrices of the first-order semi-discretization (one exponential per cutting step)."""

    averaged = True

    def prepare(self) -> None:
        self.P0 = np.empty_like(self.dde.A0)
        kern.expm(self.dde.A0 * self.dt, self.P0)
        if self._fixed is not None:
            self._Pc = self.dde.damping_matrix(self._fixed, self.omega)

    def assemble(self, depth: float) -> None:
        d = self.directional(depth)
        Pc = self._Pc if self._fixed is not None else self.dde.damping_matrix(d, self.omega)
        m = self.maps
        m.cut[:] = d.cut
        kern.sdm_assemble(depth, self.dde.A0, self.dde.E, self.dde.L, self.dde.Lv, d.Wc, Pc,
                          d.Wd, m.cut, self.dt, self.P0, m.P, m.R0, m.R1)


def time_domain_lobes(
    method: str,
    engine: FloquetEngine,
    omega: np.ndarray,
    max_depth: float,
    spectral_map_depths: int | None,
    progress: Progress | None,
    t0: float,
) -> StabilityLobes:
    """Trace the boundary with ``engine`` and package it (shared by sdm, fdm, krylov)."""
    first, second = progress, None
    if progress is not None and spectral_map_depths is not None:
        # the map costs about as much as the boundary: half of the progress each
        def first(x):
            progress(0.5 * x)

        def second(x):
            progress(0.5 + 0.5 * x)

    b = trace_boundary(engine.radius_at(omega), omega, max_depth, engine.vibration_frequency,
                       first)
    smap = None
    if spectral_map_depths is not None:
        smap = spectral_map(engine.radius_at(omega), omega, max_depth, spectral_map_depths, second)
    return StabilityLobes(
        method=method, omega_spindle=omega.copy(), depth_limit=b.depth, chatter_freq=b.chatter_freq,
        bifurcation=b.bifurcation, elapsed=time.perf_counter() - t0, spectral_map=smap,
    )


def lobes_sdm(
    problem: StabilityProblem,
    omega_spindle: np.ndarray,
    max_depth: float,
    options,
    progress: Progress | None = None,
) -> StabilityLobes:
    """Stability boundary by the first-order semi-discretization.

    Parameters
    ----------
    problem : StabilityProblem
        Modes, flutes, immersion, cutting coefficients.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    max_depth : float
        Largest axial depth searched [m].
    options : LobeOptions
        ``discretization`` (steps per tooth period), ``axial_slices``, ``spectral_map_depths``.
    progress : callable, optional
        Called with the fraction done between speeds; may raise ``Cancelled``.

    Returns
    -------
    StabilityLobes
    """
    t0 = time.perf_counter()
    omega = check_speeds(omega_spindle, max_depth)
    dde = build_dde(problem, options.discretization, options.axial_slices, max_depth)
    engine = SdmEngine(dde)
    return time_domain_lobes("sdm", engine, omega, max_depth, options.spectral_map_depths,
                             progress, t0)
