"""Frequency-domain building blocks: directional factors, tool-point receptance, frequency grids.

The frequency-domain lobe methods (:mod:`.zoa`, :mod:`.multifrequency`) need three things:

- the directional factors of the linear force law, averaged over the immersion (zero order,
  Altintas & Budak 1995) or as Fourier coefficients of the periodic directional matrix
  (Merdol & Altintas 2004);
- the 2 x 2 receptance ``G(omega)`` of the relative tool-workpiece displacement in the x-y
  plane, either synthesised from modes or interpolated from measured FRFs;
- a grid of candidate chatter frequencies fine enough to resolve every resonance.

Conventions (Altintas, *Manufacturing Automation*): x is the feed direction, y the normal, the
immersion angle ``phi`` is measured clockwise from +y, the chip thickness of a flute at ``phi`` is
``h = dx sin(phi) + dy cos(phi)`` and its force on the tool is
``{Fx, Fy} = a K_t [a(phi)] {dx, dy}`` with

    a_xx = -(sin 2phi + Kr (1 - cos 2phi)) / 2    a_xy = -((1 + cos 2phi) + Kr sin 2phi) / 2
    a_yx =  ((1 - cos 2phi) - Kr sin 2phi) / 2    a_yy =  (sin 2phi - Kr (1 + cos 2phi)) / 2

where ``Kr = K_r / K_t`` (the factor 1/2 of Altintas' ``F = a K_t A dx / 2`` is folded in here).

References
----------
Y. Altintas, E. Budak, "Analytical prediction of stability lobes in milling", CIRP Annals 44
(1995) 357-362.
S. D. Merdol, Y. Altintas, "Multi frequency solution of chatter stability for low immersion
milling", J. Manuf. Sci. Eng. 126 (2004) 459-466.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from ..model import Frf
from .problem import StabilityProblem

#: frequencies per mode: the ZOA error of linear interpolation along a lobe falls as 1/points^2
#: (0.4 % at the steepest flank of the benchmark with 2000, 9 % with 320)
_POINTS_PER_MODE = 2000
#: the modal grid covers these multiples of each natural frequency
_GRID_SPAN = (0.05, 3.0)


def _component_coefficients(radial_ratio: float) -> np.ndarray:
    """Coefficients (c0, c_cos, c_sin) of each entry of 2 [a(phi)] on (1, cos 2phi, sin 2phi).

    Returns an array of shape (2, 2, 3) so that 2 a_pq(phi) = c0 + c_cos cos 2phi + c_sin sin 2phi.
    """
    kr = radial_ratio
    return np.array(
        [
            [[-kr, kr, -1.0], [-1.0, -1.0, -kr]],
            [[1.0, -1.0, -kr], [-kr, -kr, 1.0]],
        ]
    )


def directional_matrix(entry: float, exit: float, radial_ratio: float) -> np.ndarray:
    """Average directional factors [alpha] of Altintas & Budak (1995).

    ``alpha = integral over the immersion of 2 [a(phi)] dphi``, so that the average directional
    matrix of a cutter with N uniformly spaced flutes is ``A0 = N alpha / (2 pi)`` times
    ``K_t / 2``.

    Parameters
    ----------
    entry, exit : float
        Immersion angles, clockwise from +y [rad].
    radial_ratio : float
        K_r / K_t [-].

    Returns
    -------
    ndarray, shape (2, 2)
        ``[[alpha_xx, alpha_xy], [alpha_yx, alpha_yy]]`` [rad].
    """
    return directional_fourier(entry, exit, radial_ratio, np.array([0]))[0].real * 2 * np.pi


def directional_fourier(entry: float, exit: float, radial_ratio: float, orders: np.ndarray) -> np.ndarray:
    """Fourier integrals B_r = (1/2pi) * integral of 2 [a(phi)] exp(-i r phi) dphi over the immersion.

    For a flute at ``phi = Omega t - theta`` the directional matrix over one spindle revolution has
    the Fourier coefficients ``exp(-i r theta) B_r`` (harmonics of the spindle frequency); the sum
    over N uniformly spaced flutes keeps only r = N p, with coefficient ``N B_{Np}`` on the p-th
    harmonic of the tooth-passing frequency (Merdol & Altintas 2004). The integrals are
    evaluated in closed form (the entries are combinations of 1, cos 2phi and sin 2phi).

    Parameters
    ----------
    entry, exit : float
        Immersion angles [rad].
    radial_ratio : float
        K_r / K_t [-].
    orders : ndarray of int
        Harmonic orders r of the spindle frequency.

    Returns
    -------
    ndarray of complex, shape (len(orders), 2, 2)
    """
    r = np.asarray(orders, dtype=float)
    c = _component_coefficients(radial_ratio)

    def e_int(nu: np.ndarray) -> np.ndarray:
        # integral of exp(i nu phi) over [entry, exit]; the limit nu -> 0 is the length
        out = np.empty(nu.shape, dtype=complex)
        small = np.abs(nu) < 1e-12
        nz = ~small
        out[small] = exit - entry
        out[nz] = (np.exp(1j * nu[nz] * exit) - np.exp(1j * nu[nz] * entry)) / (1j * nu[nz])
        return out

    i0 = e_int(-r)
    ip = e_int(2.0 - r)  # exp(+2 i phi) term
    im = e_int(-2.0 - r)  # exp(-2 i phi) term
    # cos 2phi = (e+ + e-)/2, sin 2phi = (e+ - e-)/(2i)
    out = (
        c[None, :, :, 0] * i0[:, None, None]
        + c[None, :, :, 1] * 0.5 * (ip + im)[:, None, None]
        + c[None, :, :, 2] * (0.5 / 1j) * (ip - im)[:, None, None]
    )
    return out / (2 * np.pi)


# ------------------------------------------------------------------------------------ receptance
@dataclass(frozen=True)
class Receptance:
    """The in-plane receptance G(omega) of the relative tool-workpiece displacement.

    Built by :func:`receptance_of`; either modal (``omega_n``, ``zeta``, ``stiffness``, ``direction``
    set) or measured (``freq`` and ``values`` set, linearly interpolated, zero outside the measured
    band).

    Parameters
    ----------
    grid : ndarray
        Candidate chatter frequencies, increasing [rad/s].
    band : float
        Highest frequency at which the receptance matters [rad/s]; harmonic windows stop here.
    omega_n, zeta, stiffness : ndarray or None
        Modal parameters [rad/s], [-], [N/m].
    direction : ndarray or None
        In-plane (x, y) components of each mode direction, shape (n, 2).
    freq : ndarray or None
        Measured frequencies [rad/s].
    values : ndarray or None
        Measured receptance at ``freq``, shape (len(freq), 2, 2) [m/N].
    """

    grid: np.ndarray
    band: float
    omega_n: np.ndarray | None = None
    zeta: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    direction: np.ndarray | None = None
    freq: np.ndarray | None = None
    values: np.ndarray | None = None

    @property
    def measured(self) -> bool:
        """True when interpolated from measured FRFs."""
        return self.freq is not None

    def at(self, omega: np.ndarray) -> np.ndarray:
        """Receptance at angular frequencies ``omega`` [rad/s] (any sign; G(-w) = conj G(w)).

        Returns
        -------
        ndarray of complex, shape omega.shape + (2, 2) [m/N]
        """
        omega = np.asarray(omega, dtype=float)
        w = np.abs(omega).ravel()
        if self.measured:
            out = np.zeros((w.size, 2, 2), dtype=complex)
            inside = (w >= self.freq[0]) & (w <= self.freq[-1])
            for p in range(2):
                for q in range(2):
                    v = self.values[:, p, q]
                    out[inside, p, q] = np.interp(w[inside], self.freq, v.real) + 1j * np.interp(
                        w[inside], self.freq, v.imag
                    )
        else:
            r = w[:, None] / self.omega_n[None, :]
            h = 1.0 / (self.stiffness[None, :] * (1 - r**2 + 2j * self.zeta[None, :] * r))
            dd = self.direction[:, :, None] * self.direction[:, None, :]
            out = np.einsum("wn,nij->wij", h, dd)
        neg = omega.ravel() < 0
        out[neg] = np.conj(out[neg])
        return out.reshape(omega.shape + (2, 2))


def modal_grid(omega_n: np.ndarray, zeta: np.ndarray, points: int = _POINTS_PER_MODE) -> np.ndarray:
    """Candidate chatter frequencies for modes: dense at each resonance, coarse away from it.

    Per mode, ``omega = omega_n (1 + zeta sinh(x))`` with x evenly spaced, so the step is about
    ``Delta x * sqrt((zeta omega_n)^2 + (omega - omega_n)^2)``: a fixed fraction of the half-power
    bandwidth at the peak and a fixed fraction of the distance from it elsewhere.

    Parameters
    ----------
    omega_n : ndarray
        Natural frequencies [rad/s].
    zeta : ndarray
        Damping ratios [-].
    points : int
        Points per mode.

    Returns
    -------
    ndarray
        Sorted, unique frequencies [rad/s].
    """
    parts = []
    lo, hi = _GRID_SPAN
    for wn, z in zip(np.atleast_1d(omega_n), np.atleast_1d(zeta)):
        x = np.linspace(np.arcsinh((lo - 1) / z), np.arcsinh((hi - 1) / z), points)
        parts.append(wn * (1 + z * np.sinh(x)))
    grid = np.unique(np.round(np.concatenate(parts), 9))
    return grid[grid > 0]


def _axis(name: str) -> int:
    return "xyz".index(name)


def measured_receptance(frfs: tuple[Frf, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The 2 x 2 in-plane receptance from measured FRFs, on the union of their frequencies.

    xx and yy are taken as measured (a direction that was not measured is rigid); a missing cross
    term is taken from its reciprocal partner (G_xy = G_yx), or zero when neither was measured.

    Parameters
    ----------
    frfs : tuple of Frf
        Measured receptances (frequencies in [Hz], values in [m/N]).

    Returns
    -------
    freq : ndarray
        Frequencies [rad/s].
    values : ndarray of complex, shape (len(freq), 2, 2)
        Receptance [m/N].
    """
    planar = [f for f in frfs if f.excitation in "xy" and f.response in "xy"]
    have = {(f.response, f.excitation) for f in planar}
    if ("x", "x") not in have and ("y", "y") not in have:
        raise InvalidInputError(
            "system.machine.frf", sorted(f"{r}{e}" for r, e in have), "a measured xx or yy receptance"
        )
    freq_hz = np.unique(np.concatenate([np.asarray(f.freq, dtype=float) for f in planar]))
    freq_hz = freq_hz[freq_hz > 0]
    values = np.zeros((freq_hz.size, 2, 2), dtype=complex)
    filled = np.zeros((2, 2), dtype=bool)
    for f in planar:
        p, q = _axis(f.response), _axis(f.excitation)
        src_f = np.asarray(f.freq, dtype=float)
        rec = np.asarray(f.receptance, dtype=complex)
        inside = (freq_hz >= src_f[0]) & (freq_hz <= src_f[-1])
        values[inside, p, q] = np.interp(freq_hz[inside], src_f, rec.real) + 1j * np.interp(
            freq_hz[inside], src_f, rec.imag
        )
        filled[p, q] = True
    for p, q in ((0, 1), (1, 0)):
        if not filled[p, q] and filled[q, p]:
            values[:, p, q] = values[:, q, p]  # reciprocity of a passive structure
    return 2 * np.pi * freq_hz, values


def receptance_of(problem: StabilityProblem) -> Receptance:
    """The receptance a frequency-domain method uses for ``problem``.

    A measured FRF, when present, is used as the tool-point receptance (the modes are then not
    used: they would count the same structure twice); otherwise the in-plane modes.

    Parameters
    ----------
    problem : StabilityProblem
        The stability problem.

    Returns
    -------
    Receptance
    """
    if problem.frf:
        freq, values = measured_receptance(problem.frf)
        if freq.size < 2:
            raise InvalidInputError("system.machine.frf", int(freq.size), "at least two frequencies > 0")
        return Receptance(grid=freq, band=float(freq[-1]), freq=freq, values=values)
    sub, d = problem.modes_xy
    if sub.count == 0:
        raise InvalidInputError(
            "system.machine.modes", "no mode in the x-y plane", "at least one mode with an x or y component"
        )
    grid = modal_grid(sub.omega_n, sub.zeta)
    return Receptance(
        grid=grid,
        band=float(grid[-1]),
        omega_n=np.ascontiguousarray(sub.omega_n, dtype=float),
        zeta=np.ascontiguousarray(sub.zeta, dtype=float),
        stiffness=np.ascontiguousarray(sub.stiffness, dtype=float),
        direction=np.ascontiguousarray(d, dtype=float),
    )


def folded_grid(base: np.ndarray, period_omega: float, max_points: int = 800) -> np.ndarray:
    """Fold a grid of frequencies into (0, omega_P / 2], keeping its local resolution.

    Every harmonic ``omega_c + k omega_P`` of a candidate ``omega_c`` in (0, omega_P/2] and its
    mirror ``-omega_c + k omega_P`` sweep all frequencies once, so a resonance anywhere in ``base``
    is resolved if the folded points are. Points closer than ``omega_P / (2 max_points)`` are
    merged. ``omega_P / 2`` itself (the flip frequency) is always the last point.

    Parameters
    ----------
    base : ndarray
        Frequencies [rad/s].
    period_omega : float
        The fundamental frequency omega_P of the periodic system [rad/s].
    max_points : int
        Resolution limit of the folded grid.

    Returns
    -------
    ndarray
        Increasing frequencies in (0, omega_P/2] [rad/s].
    """
    half = 0.5 * period_omega
    f = np.mod(base, period_omega)
    f = np.where(f > half, period_omega - f, f)
    f = np.sort(np.concatenate([f, np.linspace(0, half, 41)[1:]]))
    step = half / max_points
    f = f[(f > step) & (f < half * (1 - 1e-9))]
    # one point per bin of width `step`: merges near-duplicates, keeps resolution where it is needed
    _, first = np.unique(np.floor(f / step), return_index=True)
    out = f[first]
    return np.append(out, half)
