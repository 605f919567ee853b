"""Spindle-harmonic forces of a rigid cut with runout, to compare with a recording's spectrum.

With runout rho at angle lambda, flute j's edge radius is R + rho cos(theta_j - lambda) (the
simulator's convention, theta_j the flute's lag behind flute 1), and it removes the chip
h_j = min over k = 1..N of (k f_z sin(phi) + r_j - r_{j-k}), clamped at zero: the surface is the
innermost of those the earlier flutes left, so where runout exceeds the feed and flute j-1
misses, flute j cuts what flute j-2 left (the previous flute alone, f_z sin(phi) + r_j - r_{j-1},
holds while every flute cuts). The mechanistic law (Altintas 2012, eqs. 2.42-2.43, times -1 for the
workpiece) gives the forces over one revolution, whose Fourier coefficients at the spindle orders
are what a dynamometer records of a stable cut. An evenly pitched cutter without runout has only
tooth orders; runout adds every spindle order.
"""

from __future__ import annotations

import numpy as np

#: samples per revolution of the rigid force model
SAMPLES = 1024


def runout_harmonics(flute_angles: np.ndarray, runout: float, runout_angle: float, depth: float, feed: float,
                     entry: float, exit_: float, K: np.ndarray, orders: int) -> np.ndarray:
    """Amplitudes of the workpiece forces Fx, Fy at spindle orders 1..``orders``.

    Parameters
    ----------
    flute_angles : ndarray
        Lag of each flute behind flute 1 [rad].
    runout : float
        Radial runout rho [m].
    runout_angle : float
        Its angle from flute 1, in the flute-lag sense [rad].
    depth, feed : float
        Axial depth and feed per tooth [m].
    entry, exit_ : float
        Immersion angles, clockwise from +y [rad].
    K : ndarray, shape (>= 5,)
        K_t, K_r, K_a [N/m^2], K_te, K_re [N/m] (temperature factor applied).
    orders : int
        Highest spindle order.

    Returns
    -------
    ndarray, shape (2, orders)
        [N].
    """
    theta = np.asarray(flute_angles, dtype=float)
    nf = theta.size
    r = runout * np.cos(theta - runout_angle)
    # dr[k - 1, j] = r_j - r_{j-k}: flute j follows flute j-1 (flute 0 the last), and k flutes back
    dr = np.array([r - np.roll(r, k) for k in range(1, nf + 1)])
    passes = np.arange(1, nf + 1)[:, None]
    spin = np.arange(SAMPLES) * 2 * np.pi / SAMPLES
    fx, fy = np.zeros(SAMPLES), np.zeros(SAMPLES)
    Kt, Kr, Kte, Kre = K[0], K[1], K[3], K[4]
    for j in range(nf):
        phi = np.mod(spin - theta[j], 2 * np.pi)
        on = (phi >= entry) & (phi <= exit_)
        h = np.maximum(np.min(passes * feed * np.sin(phi)[None, :] + dr[:, j, None], axis=0), 0.0)
        engaged = on & (h > 0)
        ft = (Kt * h + Kte) * depth * engaged
        fr = (Kr * h + Kre) * depth * engaged
        fx -= -ft * np.cos(phi) - fr * np.sin(phi)
        fy -= ft * np.sin(phi) - fr * np.cos(phi)
    out = np.empty((2, orders))
    for q, f in enumerate((fx, fy)):
        c = np.fft.rfft(f) / SAMPLES
        out[q] = 2 * np.abs(c[1: orders + 1])
    return out
