"""Stability lobe methods behind one contract and one registry.

Every method is a function::

    lobes_<name>(problem: StabilityProblem, omega_spindle: ndarray, max_depth: float,
                 options: LobeOptions, progress: Progress | None) -> StabilityLobes

that returns, for each spindle speed [rad/s], the smallest unstable axial depth [m] (NaN where the
cut is stable up to ``max_depth``), the chatter frequency [Hz] and the kind of bifurcation.
:data:`METHODS` maps the names of the wire format to these functions; :func:`compute_lobes` picks
one, and an unknown name raises an error listing the valid ones.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from ..model import MillingSystem
from ..results import StabilityLobes
from .problem import Progress, StabilityProblem, build_problem

#: method name -> "module:function" (imported on first use, so that importing the registry is cheap)
METHODS: dict[str, str] = {
    "zoa": "solver.stability.zoa:lobes_zoa",
    "multifrequency": "solver.stability.multifrequency:lobes_multifrequency",
    "sdm": "solver.stability.sdm:lobes_sdm",
    "fdm": "solver.stability.fdm:lobes_fdm",
    "krylov": "solver.stability.krylov:lobes_krylov",
}

#: time-domain steps per period of the chatter vibration below which the boundary is reported as
#: under-resolved: the second-order error is then above a few percent, and of the unconservative
#: sign (benchmark mode at 1500 rpm: 3.3 % at 10 steps, 90 % at 2.2 steps; see test_api.py)
MIN_STEPS_PER_VIBRATION = 10

#: above this many modes, ``auto`` picks the matrix-free Floquet method (SDM's per-step
#: exponential grows as n^3: ~3 s of CPU for 12 modes and 200 speeds, ~12 s for 20; krylov ~3 s
#: for 20)
KRYLOV_MODES = 12


@dataclass(frozen=True)
class LobeOptions:
    """Options shared by the lobe methods.

    Parameters
    ----------
    discretization : int
        Time intervals per tooth period (sdm, fdm, krylov).
    order : int
        Interpolation order of fdm (1 or 2).
    axial_slices : int or None
        Axial slices of a helical cutter; None chooses from the helix.
    spectral_map_depths : int or None
        If given, also compute the spectral radius on a speed x depth grid of this many depths.
    harmonics : int or None
        Highest Fourier order of the directional matrix kept by multifrequency (None: all).
    """

    discretization: int = 40
    order: int = 1
    axial_slices: int | None = None
    spectral_map_depths: int | None = None
    harmonics: int | None = None


def resolve_method(method: str, problem: StabilityProblem) -> str:
    """The concrete method for ``method`` (``auto`` chosen from the problem)."""
    if method == "auto":
        if problem.modes.count == 0:
            return "zoa"  # a measured FRF only: frequency domain
        return "krylov" if problem.modes.count > KRYLOV_MODES else "sdm"
    if method not in METHODS:
        raise InvalidInputError("method", method, "one of " + ", ".join([*METHODS, "auto"]))
    return method


def method_function(name: str):
    """The lobe function registered under ``name``."""
    module, func = METHODS[name].split(":")
    return getattr(importlib.import_module(module), func)


def compute_lobes(
    system: MillingSystem,
    omega_spindle: np.ndarray,
    max_depth: float,
    method: str = "auto",
    options: LobeOptions = LobeOptions(),
    progress: Progress | None = None,
) -> StabilityLobes:
    """Stability boundary of ``system`` at spindle speeds ``omega_spindle``.

    Parameters
    ----------
    system : MillingSystem
        The system with its cut.
    omega_spindle : array_like
        Spindle speeds [rad/s].
    max_depth : float
        Largest axial depth searched [m].
    method : str
        A name of :data:`METHODS` or ``"auto"``.
    options : LobeOptions
        Discretization and output options.
    progress : callable, optional
        Called with the fraction done; may raise :class:`~solver.errors.Cancelled`.

    Returns
    -------
    StabilityLobes
    """
    problem = build_problem(system)
    name = resolve_method(method, problem)
    omega = np.ascontiguousarray(np.atleast_1d(omega_spindle), dtype=float)
    lobes = method_function(name)(problem, omega, float(max_depth), options, progress)
    if name in ("sdm", "fdm", "krylov"):
        warnings = resolution_warnings(lobes, problem.flutes, options.discretization)
        lobes = dataclasses.replace(lobes, warnings=lobes.warnings + warnings)
    return lobes


def resolution_warnings(lobes: StabilityLobes, flutes: int, discretization: int) -> tuple[str, ...]:
    """Warn where ``discretization`` steps per tooth pass resolve the chatter vibration too coarsely.

    Parameters
    ----------
    lobes : StabilityLobes
        A time-domain boundary.
    flutes : int
        Number of flutes (the step is a tooth period / ``discretization``).
    discretization : int
        Steps per tooth period.

    Returns
    -------
    tuple of str
        One message naming the speeds, the fewest steps per vibration period and the
        discretization that resolves them all; empty when every speed is resolved.
    """
    tooth_period = 2 * np.pi / (flutes * lobes.omega_spindle)
    cycles = lobes.chatter_freq * tooth_period  # chatter periods per tooth pass (NaN: no limit)
    with np.errstate(invalid="ignore", divide="ignore"):
        steps = discretization / cycles
    bad = np.isfinite(steps) & (steps < MIN_STEPS_PER_VIBRATION)
    if not bad.any():
        return ()
    rpm = lobes.omega_spindle[bad] * 60 / (2 * np.pi)
    worst = int(np.argmin(np.where(bad, steps, np.inf)))
    # 10 % spare: the chatter frequency itself moves a little as the discretization is refined
    needed = int(math.ceil(1.1 * MIN_STEPS_PER_VIBRATION * np.nanmax(cycles[bad])))
    return (
        f"discretization {discretization} resolves the chatter vibration with fewer than "
        f"{MIN_STEPS_PER_VIBRATION} steps per period at {int(bad.sum())} of {bad.size} speeds "
        f"({rpm.min():.0f}-{rpm.max():.0f} rpm; {steps[worst]:.1f} at "
        f"{lobes.omega_spindle[worst] * 60 / (2 * np.pi):.0f} rpm): the depth limit there is "
        f"over-estimated; discretization {needed} resolves them",
    )


__all__ = [
    "METHODS",
    "LobeOptions",
    "StabilityProblem",
    "build_problem",
    "compute_lobes",
    "resolve_method",
]
