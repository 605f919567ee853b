"""Boundary tracer shared by the time-domain methods.

Per spindle speed the critical depth is the smallest depth b at which the spectral radius of the
monodromy map reaches one. Rather than scanning a speed x depth grid, the tracer

1. predicts the root from the previous speeds (continuation: the boundary is continuous between
   lobe intersections),
2. brackets it with steps that start small and grow geometrically (at most ``MAX_STEP``),
   going down first when the prediction is already unstable; where log(rho) forms a hump just
   below zero between steps (a narrow unstable band may have been stepped over), the top of
   the hump is searched by golden section first, and
3. refines the bracket by the Illinois variant of regula falsi on log(rho) against log(b) to a
   relative width of ``rtol``.

One probe further down (at ``PROBE`` times the bracket's lower end) guards against an unstable
band below the bracket (the *smallest* unstable depth is wanted; stability islands above it do
not count); if it is unstable, the search restarts from the bottom.

The chatter frequency follows from the critical multiplier mu of period T:
f = (arg mu + 2 pi k) / (2 pi T), with k the dominant harmonic of the critical Floquet solution
(:meth:`~solver.stability.dde.FloquetEngine.vibration_frequency`; without it, k puts f
closest to the natural frequency of the mode that dominates the Floquet vector). The bifurcation is ``flip`` when mu is real
and negative (period doubling), ``hopf`` otherwise (secondary Hopf, quasi-periodic chatter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import InvalidInputError
from ..results import SpectralMap
from .problem import Progress, check_speeds

#: relative width of the final bracket on the depth
RTOL = 1e-4
#: first continuation step (relative) and the largest step of the bracketing search
FIRST_STEP = 0.02
MAX_STEP = 0.25
#: lowest depth probed, relative to the search limit
MIN_DEPTH = 1e-4
#: a search without a prediction starts at this fraction of the limit and steps up by SCAN_STEP
#: (relative): log(64) / log(1.3) = 16 evaluations to show stability up to the limit
SCAN_START = 1.0 / 64.0
SCAN_STEP = 0.3
#: a stable hump of log(rho) this close to zero is searched for a narrow unstable band on top
NEAR = 0.05
HUMP_ITERATIONS = 12
#: depth of the guard probe below a bracket, relative to its lower end
PROBE = 0.6
#: log(rho) above this is treated as this (an overflowing map reports rho = inf)
LOG_RHO_CAP = 50.0
#: a multiplier is real (flip) when its imaginary part is below this fraction of its modulus
REAL_TOL = 1e-9


@dataclass(frozen=True)
class Multiplier:
    """Dominant Floquet multiplier at one depth: modulus [-], value [-], its (complex) vector.

    ``mu`` is the member of a conjugate pair with Im mu >= 0; ``xvec`` its Floquet vector in the
    state layout of :mod:`solver.stability.dde` (x part first).
    """

    rho: float
    mu: complex
    xvec: np.ndarray


#: per speed: a function depth [m] -> dominant multiplier
RadiusFunction = Callable[[float], Multiplier]


@dataclass(frozen=True)
class BoundaryPoint:
    """Critical depth [m] (NaN: stable up to the limit), its multiplier (or None) and the depth it
    belongs to [m] (the unstable end of the final bracket), evaluations, d log(rho) / d log(b)."""

    depth: float
    multiplier: Multiplier | None
    evaluations: int
    slope: float | None = None
    at: float = math.nan



class _Memo:
    """log(rho) at depths of one speed, evaluated once each."""

    def __init__(self, radius: RadiusFunction):
        self.radius = radius
        self.values: dict[float, Multiplier] = {}

    def __call__(self, b: float) -> float:
        m = self.values.get(b)
        if m is None:
            m = self.radius(b)
            self.values[b] = m
        # an overflowing map (rho = inf) counts as very unstable; the cap keeps the secant finite
        return min(math.log(max(m.rho, 1e-300)), LOG_RHO_CAP)


def _scan_up(f: _Memo, lo: float, flo: float, max_depth: float, step: float, grow: bool = True):
    """From a stable depth ``lo`` step up until unstable; (lo, flo, hi, fhi) or None if stable.

    A step may jump over a narrow unstable band; where log(rho) rises to within ``NEAR`` of zero
    and falls again (a hump), the hump's top is searched before the scan goes on.
    """
    prev = None  # (depth, log rho) before lo
    while lo < max_depth:
        hi = min(lo * (1.0 + step), max_depth)
        fhi = f(hi)
        if fhi >= 0.0:
            return lo, flo, hi, fhi
        if prev is not None and flo > prev[1] and flo > fhi and flo > -NEAR:
            bracket = _hump(f, prev[0], lo, flo, hi)
            if bracket is not None:
                return bracket
        prev = (lo, flo)
        lo, flo = hi, fhi
        if grow:
            step = min(2.0 * step, MAX_STEP)
    return None


def _hump(f: _Memo, a: float, b: float, fb: float, c: float):
    """Golden-section search for the top of log(rho) on [a, c] around b (f(b) above both ends);
    a bracket (stable, unstable) as soon as an unstable depth is met, else None."""
    g = 0.381966011250105
    for _ in range(HUMP_ITERATIONS):
        if c - a <= 1e-3 * c:
            break
        # probe the larger side of the current best point
        x = b + g * (c - b) if (c - b) > (b - a) else b - g * (b - a)
        fx = f(x)
        if fx >= 0.0:
            # the nearest stable point below x: b if x lies above it, else a (both stable)
            lo = b if b < x else a
            return lo, f(lo), x, fx
        if fx > fb:
            if x > b:
                a, b, fb = b, x, fx
            else:
                c, b, fb = b, x, fx
        else:
            if x > b:
                c = x
            else:
                a = x
    return None


def _scan_down(f: _Memo, hi: float, fhi: float, b_min: float, step: float):
    """From an unstable depth ``hi`` step down until stable; (lo, flo, hi, fhi) or None."""
    while hi > b_min:
        lo = max(hi / (1.0 + step), b_min)
        flo = f(lo)
        if flo < 0.0:
            return lo, flo, hi, fhi
        hi, fhi = lo, flo
        step = min(2.0 * step, MAX_STEP)
    return None


def _illinois(f: _Memo, lo, flo, hi, fhi, rtol):
    """Refine a bracket flo < 0 <= fhi on log(b) to relative width rtol.

    Returns the root, the bracket's unstable end and the secant slope d log(rho) / d log(b).
    """
    a, fa, c, fc = lo, flo, hi, fhi  # fa, fc: Illinois-modified values
    fat, fct = flo, fhi  # true values at the ends
    side = 0
    for _ in range(100):
        if c - a <= rtol * c:
            break
        la, lc = math.log(a), math.log(c)
        t = lc - fc * (lc - la) / (fc - fa) if fc != fa else 0.5 * (la + lc)
        # keep the new point strictly inside the bracket
        t = min(max(t, la + 0.01 * (lc - la)), lc - 0.01 * (lc - la))
        b = math.exp(t)
        ft = f(b)
        if ft >= 0.0:
            c, fc, fct = b, ft, ft
            if side == 1:
                fa *= 0.5
            side = 1
        else:
            a, fa, fat = b, ft, ft
            if side == -1:
                fc *= 0.5
            side = -1
    la, lc = math.log(a), math.log(c)
    root = la - fat * (lc - la) / (fct - fat) if fct != fat else lc
    slope = (fct - fat) / (lc - la) if lc > la else None
    return math.exp(min(max(root, la), lc)), c, slope


def find_critical_depth(
    radius: RadiusFunction,
    max_depth: float,
    guess: float | None,
    rtol: float = RTOL,
    slope: float | None = None,
) -> BoundaryPoint:
    """Smallest depth in (0, max_depth] with spectral radius >= 1 at one speed.

    Parameters
    ----------
    radius : callable
        Depth [m] -> :class:`Multiplier`.
    max_depth : float
        Search limit [m].
    guess : float or None
        Predicted critical depth [m] (continuation); None starts a scan from the bottom.
    rtol : float
        Relative accuracy of the depth [-].
    slope : float, optional
        d log(rho) / d log(b) at the previous speed's root: sizes the first bracketing step so
        that a good prediction is bracketed tightly (Illinois then needs one or two steps).
    """
    f = _Memo(radius)
    b_min = MIN_DEPTH * max_depth
    bracket = None
    if guess is not None and b_min < guess <= max_depth:
        fg = f(guess)
        step = FIRST_STEP
        if slope is not None and slope > 0.0:
            # overshoot the secant prediction by 30 % (plus a margin) to bracket it
            step = min(max(math.expm1(1.3 * abs(fg) / slope) + 2.0 * rtol, 2.0 * rtol), MAX_STEP)
        if fg < 0.0:
            bracket = _scan_up(f, guess, fg, max_depth, step)
        else:
            bracket = _scan_down(f, guess, fg, b_min, step)
        # a stable guess says nothing about the depths below it, nor does a bracket reached
        # from above: one probe well below guards against an unstable band lower down
        low = bracket[0] if bracket is not None else guess
        probe = PROBE * low
        if probe > b_min and f(probe) >= 0.0:
            bracket = None  # an unstable band lies lower still: search from the bottom
        elif bracket is None and fg < 0.0:
            return BoundaryPoint(math.nan, None, len(f.values))  # stable up to the limit
    if bracket is None:
        start = max(b_min, max_depth * SCAN_START)
        fs = f(start)
        if fs >= 0.0:
            bracket = _scan_down(f, start, fs, b_min, SCAN_STEP)
            if bracket is None:
                return BoundaryPoint(b_min, f.values[b_min], len(f.values), 0.0, b_min)
        else:
            bracket = _scan_up(f, start, fs, max_depth, SCAN_STEP, grow=False)
            if bracket is None:
                return BoundaryPoint(math.nan, None, len(f.values))
    root, hi, slope = _illinois(f, *bracket, rtol)
    return BoundaryPoint(root, f.values[hi], len(f.values), slope, hi)


@dataclass(frozen=True)
class Boundary:
    """Traced boundary: depth [m], chatter frequency [Hz], bifurcation, evaluations per speed."""

    depth: np.ndarray
    chatter_freq: np.ndarray
    bifurcation: tuple[str, ...]
    evaluations: np.ndarray


def classify(mu: complex) -> str:
    """``flip`` for a real negative multiplier, ``hopf`` otherwise."""
    if abs(mu.imag) <= REAL_TOL * abs(mu) and mu.real < 0.0:
        return "flip"
    return "hopf"


def chatter_frequency(mu: complex, period: float, mode_freq: float) -> float:
    """Frequency [Hz] of the vibration with multiplier ``mu`` over ``period`` [s] closest to
    ``mode_freq`` [Hz]: f = (+-arg mu + 2 pi k) / (2 pi T)."""
    theta = abs(math.atan2(mu.imag, mu.real)) / (2.0 * math.pi)
    best = math.nan
    for sgn in (1.0, -1.0):
        k = round(mode_freq * period - sgn * theta)
        for kk in (k - 1, k, k + 1):
            fc = (sgn * theta + kk) / period
            if fc > 0 and (math.isnan(best) or abs(fc - mode_freq) < abs(best - mode_freq)):
                best = fc
    return best


def trace_boundary(
    radius_at: Callable[[int], RadiusFunction],
    omega_spindle: np.ndarray,
    max_depth: float,
    frequency_of: Callable[[float, Multiplier], float],
    progress: Progress | None = None,
    rtol: float = RTOL,
) -> Boundary:
    """Critical depth at every speed, with continuation from speed to speed.

    Parameters
    ----------
    radius_at : callable
        Speed index -> radius function of the depth at that speed.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    max_depth : float
        Search limit [m].
    frequency_of : callable
        (depth [m], multiplier) -> chatter frequency [Hz], called right after the speed's search
        (e.g. :meth:`~solver.stability.dde.FloquetEngine.vibration_frequency`).
    progress : callable, optional
        Called with the fraction done between speeds; may raise ``Cancelled``.
    rtol : float
        Relative accuracy of the depth [-].
    """
    ns = omega_spindle.size
    depth = np.full(ns, np.nan)
    freq = np.full(ns, np.nan)
    bif = [""] * ns
    evals = np.zeros(ns, dtype=np.int64)
    history: list[float] = []
    slope = None
    for i in range(ns):
        if progress is not None:
            progress(i / ns)
        guess = None
        if history and math.isfinite(history[-1]):
            guess = history[-1]
            if len(history) > 1 and math.isfinite(history[-2]):
                # linear extrapolation in speed, bounded so a lobe cusp cannot throw it far off
                guess *= min(max(history[-1] / history[-2], 0.8), 1.25)
        pt = find_critical_depth(radius_at(i), max_depth, guess, rtol, slope if guess else None)
        slope = pt.slope
        evals[i] = pt.evaluations
        depth[i] = pt.depth
        history.append(pt.depth)
        if pt.multiplier is not None and math.isfinite(pt.depth):
            mu = pt.multiplier.mu
            freq[i] = frequency_of(pt.at, pt.multiplier)
            bif[i] = classify(mu)
    if progress is not None:
        progress(1.0)
    return Boundary(depth, freq, tuple(bif), evals)


def spectral_map(
    radius_at: Callable[[int], RadiusFunction],
    omega_spindle: np.ndarray,
    max_depth: float,
    count: int,
    progress: Progress | None = None,
) -> SpectralMap:
    """Spectral radius on the grid of ``omega_spindle`` x ``count`` depths from 0 to ``max_depth``.

    Parameters
    ----------
    radius_at, omega_spindle, progress
        As in :func:`trace_boundary`.
    max_depth : float
        Largest depth of the grid [m].
    count : int
        Number of depths (>= 2).

    A radius above ``exp(LOG_RHO_CAP)`` (about 5e21), or one the map overflowed on, is given as
    that cap.
    """
    if count < 2:
        raise InvalidInputError("spectral_map_depths", count, "an integer >= 2")
    depths = np.linspace(0.0, max_depth, int(count))
    rho = np.empty((omega_spindle.size, depths.size))
    for i in range(omega_spindle.size):
        if progress is not None:
            progress(i / omega_spindle.size)
        radius = radius_at(i)
        for j, b in enumerate(depths):
            rho[i, j] = radius(float(b)).rho
    # an overflowing map (rho = inf, or NaN from its eigenvalues) is very unstable: the same cap
    # as the boundary tracer's, so that the map stays a finite number everywhere
    cap = math.exp(LOG_RHO_CAP)
    rho = np.where(np.isfinite(rho), np.minimum(rho, cap), cap)
    if progress is not None:
        progress(1.0)
    return SpectralMap(omega_spindle=omega_spindle.copy(), depth=depths, spectral_radius=rho)
