"""Frozen result dataclasses returned by the numerics (SI units)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LobeCurve:
    """One lobe of a frequency-domain method: speeds [rad/s], depth [m], chatter freq [Hz]."""

    lobe_number: int
    omega_spindle: np.ndarray
    depth: np.ndarray
    chatter_freq: np.ndarray


@dataclass(frozen=True)
class SpectralMap:
    """Spectral radius of the monodromy map on a grid: speeds [rad/s] x depths [m]."""

    omega_spindle: np.ndarray
    depth: np.ndarray
    spectral_radius: np.ndarray  # shape (speeds, depths)


@dataclass(frozen=True)
class StabilityLobes:
    """A stability boundary.

    Parameters
    ----------
    method : str
        Name of the method that produced it.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    depth_limit : ndarray
        Smallest unstable axial depth at each speed [m]; NaN where stable up to the search limit.
    chatter_freq : ndarray
        Dominant chatter frequency at the limit [Hz]; NaN where there is no limit.
    bifurcation : tuple of str
        ``"hopf"``, ``"flip"`` or ``""`` (no limit) at each speed.
    elapsed : float
        Solver wall time [s].
    lobes : tuple of LobeCurve, optional
        Individual lobes (frequency-domain methods).
    spectral_map : SpectralMap, optional
        Spectral radius on a grid (time-domain methods, on request).
    warnings : tuple of str
        What the caller should know about the accuracy of this boundary.
    """

    method: str
    omega_spindle: np.ndarray
    depth_limit: np.ndarray
    chatter_freq: np.ndarray
    bifurcation: tuple[str, ...]
    elapsed: float
    lobes: tuple[LobeCurve, ...] | None = None
    spectral_map: SpectralMap | None = None
    warnings: tuple[str, ...] = ()
