"""Zero-order approximation (ZOA) of milling stability (Altintas & Budak 1995).

The periodic directional matrix of the cut is replaced by its average over one revolution, which
turns the delay equation into a time-invariant one with the closed-form solution of Altintas &
Budak: per chatter frequency ``omega_c``, the eigenvalues ``lam`` of the oriented receptance
``[alpha][G(i omega_c)]`` give the critical depth ``a = 2 pi / (N K_t Re lam)`` and, per lobe
number ``k``, the tooth period ``T = (pi + 2 arg lam + 2 k pi) / omega_c``. Sweeping
``omega_c`` over the resonances draws every lobe; the boundary is their lower envelope.

Works from modes or from a measured FRF (:func:`.frf.receptance_of`). A cutter with variable
pitch has no lobe numbers (the tooth delays differ); its boundary is solved per speed with the
zero-order form of Altintas, Engin & Budak (1999). Helix and process damping are not part of the
zero-order model and are ignored.

References
----------
Y. Altintas, E. Budak, "Analytical prediction of stability lobes in milling", CIRP Annals 44
(1995) 357-362.
Y. Altintas, S. Engin, E. Budak, "Analytical stability prediction and design of variable pitch
cutters", J. Manuf. Sci. Eng. 121 (1999) 173-178.
T. L. Schmitz, K. S. Smith, *Machining Dynamics*, Springer (2009).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..kernels import frequency as kern
from ..results import LobeCurve, StabilityLobes
from .frf import Receptance, directional_matrix, receptance_of
from .problem import Progress, StabilityProblem, check_speeds

#: lobes are kept for charts up to this multiple of the depth searched
_CURVE_DEPTH = 1.5
#: ... and over the requested speeds widened by this fraction on either side
_CURVE_SPEED_MARGIN = 0.1
#: lobes are returned for charts up to this lobe number (beyond, a chart shows a grey band)
_MAX_CURVES = 400
#: lobe samples (lobes x frequencies x 2) beyond which the boundary is the absolute limit
_ENVELOPE_WORK = 4e8


@dataclass(frozen=True)
class OrientedReceptance:
    """Eigenvalue branches of ``[alpha][G]`` on a frequency grid.

    Parameters
    ----------
    omega : ndarray
        Chatter frequencies [rad/s].
    lam : ndarray of complex, shape (2, n)
        The two eigenvalues at each frequency, continued along the grid [m/N].
    """

    omega: np.ndarray
    lam: np.ndarray



def oriented_receptance(problem: StabilityProblem, receptance: Receptance | None = None) -> OrientedReceptance:
    """Eigenvalue branches of the oriented receptance of ``problem`` (Altintas & Budak 1995).

    Parameters
    ----------
    problem : StabilityProblem
        The problem (immersion, K_r / K_t, modes or measured FRF).
    receptance : Receptance, optional
        Receptance to use; default :func:`.frf.receptance_of` of the problem.

    Returns
    -------
    OrientedReceptance
    """
    rec = receptance_of(problem) if receptance is None else receptance
    omega = np.ascontiguousarray(rec.grid, dtype=float)
    g = rec.at(omega)
    alpha = np.ascontiguousarray(directional_matrix(problem.entry, problem.exit, problem.K_r / problem.K_t))
    lam = np.empty((2, omega.size), dtype=complex)
    cols = [np.ascontiguousarray(g[:, p, q]) for p, q in ((0, 0), (0, 1), (1, 0), (1, 1))]
    kern.zoa_eigenvalues(alpha, *cols, lam)
    return OrientedReceptance(omega=omega, lam=lam)


def _lobe_curves(orr: OrientedReceptance, flutes: int, K_t: float, k_max: int,
                 speed_lo: float, speed_hi: float, depth_hi: float) -> tuple[LobeCurve, ...]:
    """The visible pieces of every lobe (one curve per lobe number and contiguous piece)."""
    curves = []
    for b in range(2):
        lam = orr.lam[b]
        ok = lam.real > 0
        depth = np.full(lam.shape, np.inf)
        depth[ok] = 2 * np.pi / (flutes * K_t * lam.real[ok])
        eps = np.pi + 2 * np.arctan2(lam.imag, lam.real)
        for k in range(k_max + 1):
            with np.errstate(divide="ignore"):
                speed = 2 * np.pi * orr.omega / (flutes * (eps + 2 * np.pi * k))
            show = ok & (depth <= depth_hi) & (speed >= speed_lo) & (speed <= speed_hi)
            if not show.any():
                continue
            # contiguous runs of visible samples
            edges = np.flatnonzero(np.diff(np.concatenate([[0], show.astype(np.int8), [0]])))
            for start, stop in zip(edges[::2], edges[1::2]):
                if stop - start < 2:
                    continue
                sl = slice(start, stop)
                curves.append(
                    LobeCurve(
                        lobe_number=k,
                        omega_spindle=speed[sl].copy(),
                        depth=depth[sl].copy(),
                        chatter_freq=orr.omega[sl] / (2 * np.pi),
                    )
                )
    return tuple(curves)


def lobes_zoa(
    problem: StabilityProblem,
    omega_spindle: np.ndarray,
    max_depth: float,
    options=None,
    progress: Progress | None = None,
) -> StabilityLobes:
    """Stability lobes by the zero-order approximation (Altintas & Budak 1995).

    Parameters
    ----------
    problem : StabilityProblem
        The stability problem; a measured FRF in it is used instead of the modes.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    max_depth : float
        Largest axial depth searched [m].
    options : LobeOptions, optional
        Not used by this method (accepted for the common contract).
    progress : callable, optional
        Called with the fraction done.

    Returns
    -------
    StabilityLobes
        ``depth_limit`` is the lower envelope of the lobes at each speed (NaN above
        ``max_depth``), ``bifurcation`` is ``"hopf"`` (ZOA has no flip solutions), ``lobes``
        holds each lobe number's curves (uniform pitch, up to lobe number 400; below about
        1 rpm the lobes crowd into a band and the boundary is the absolute limit).

    Notes
    -----
    Lobe number ``k`` counts whole chatter waves between two teeth (Altintas & Budak 1995):
    ``k = 0`` is the rightmost (fastest) lobe.
    """
    t0 = time.perf_counter()
    omega = check_speeds(omega_spindle, max_depth)
    if progress is not None:
        progress(0.0)
    orr = oriented_receptance(problem)
    order = np.argsort(omega, kind="stable")
    speeds = np.ascontiguousarray(omega[order])
    depth = np.full(speeds.size, np.inf)
    freq = np.zeros(speeds.size)
    N = problem.flutes
    curves = None
    k_max = int(min(np.floor(orr.omega[-1] / (N * speeds[0])) + 1, 2**31 - 1))
    if problem.uniform_pitch and 2.0 * (k_max + 1) * orr.omega.size > _ENVELOPE_WORK:
        # speeds so low that the lobes crowd into a band (k_max grows as 1/speed): their lower
        # envelope is the absolute limit of the structure to well below 0.1 %
        ok = orr.lam.real > 0
        lim = np.where(ok, 2 * np.pi / (N * problem.K_t * np.where(ok, orr.lam.real, 1.0)), np.inf)
        b, i = np.unravel_index(np.argmin(lim), lim.shape)
        depth[:] = lim[b, i]
        freq[:] = orr.omega[i]
    elif problem.uniform_pitch:
        kern.zoa_lobe_envelope(orr.omega, orr.lam, N, float(problem.K_t), k_max, speeds, depth, freq)
        if k_max <= _MAX_CURVES:
            curves = _lobe_curves(
                orr, N, float(problem.K_t), k_max,
                speeds[0] * (1 - _CURVE_SPEED_MARGIN), speeds[-1] * (1 + _CURVE_SPEED_MARGIN),
                _CURVE_DEPTH * max_depth,
            )
    else:
        pitch = np.ascontiguousarray(problem.pitch, dtype=float)
        kern.zoa_pitch_scan(orr.omega, orr.lam, pitch, float(problem.K_t), speeds, depth, freq)
    return _finish("zoa", omega, order, depth, freq / (2 * np.pi), None, max_depth, t0, curves, progress)


def _finish(method, omega, order, depth, freq_hz, kinds, max_depth, t0, curves, progress) -> StabilityLobes:
    """Undo the speed sort, mark speeds stable up to ``max_depth`` and pack the result."""
    out_depth = np.full(omega.size, np.nan)
    out_freq = np.full(omega.size, np.nan)
    out_kind = [""] * omega.size
    limited = np.isfinite(depth) & (depth <= max_depth)
    for j, i in enumerate(order):
        if limited[j]:
            out_depth[i] = depth[j]
            out_freq[i] = freq_hz[j]
            out_kind[i] = "hopf" if kinds is None else kinds[j]
    if progress is not None:
        progress(1.0)
    return StabilityLobes(
        method=method,
        omega_spindle=omega,
        depth_limit=out_depth,
        chatter_freq=out_freq,
        bifurcation=tuple(out_kind),
        elapsed=time.perf_counter() - t0,
        lobes=curves,
    )
