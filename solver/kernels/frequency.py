"""Kernels of the zero-order (Altintas-Budak) frequency-domain stability solution.

Symbols: ``lam`` are the eigenvalues of the oriented receptance ``[alpha][G(i omega)]`` (Altintas
& Budak 1995, the characteristic equation of the averaged system, in the eigenvalue form of
Schmitz & Smith, *Machining Dynamics*);
``N`` flutes, ``K_t`` the tangential coefficient [N/m^2]. The critical depth and the spindle speed
of lobe ``k`` follow from the critical-depth and phase relations of Altintas & Budak:

    a_lim = 2 pi / (N K_t Re lam),    omega_c T = pi + 2 arg(lam) + 2 k pi,    Omega = 2 pi / (N T)

(the phase is written for ``lam``; Altintas writes it for ``Lambda = -1/lam``, where
``psi_Lambda = -arg(lam)``). Every kernel returns 0 on success.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit


@jit
def zoa_eigenvalues(alpha, gxx, gxy, gyx, gyy, out):
    """Eigenvalues of ``[alpha][G]`` at each frequency, continued smoothly along the frequency axis.

    Altintas & Budak (1995), characteristic equation ``det([I] + Lambda [alpha][G]) = 0`` with the 2 x 2
    oriented receptance; the quadratic is solved in closed form and the two roots are swapped
    where that keeps each branch continuous (the order of the closed form is arbitrary).

    Parameters
    ----------
    alpha : (2, 2) float64
        Average directional factors [rad].
    gxx, gxy, gyx, gyy : (n,) complex128
        Receptance entries [m/N].
    out : (2, n) complex128
        Filled with the two eigenvalue branches [m/N].
    """
    n = gxx.shape[0]
    for i in range(n):
        m00 = alpha[0, 0] * gxx[i] + alpha[0, 1] * gyx[i]
        m01 = alpha[0, 0] * gxy[i] + alpha[0, 1] * gyy[i]
        m10 = alpha[1, 0] * gxx[i] + alpha[1, 1] * gyx[i]
        m11 = alpha[1, 0] * gxy[i] + alpha[1, 1] * gyy[i]
        half_tr = 0.5 * (m00 + m11)
        disc = np.sqrt(0.25 * (m00 - m11) ** 2 + m01 * m10)
        l1 = half_tr + disc
        l2 = half_tr - disc
        if i > 0:
            keep = abs(l1 - out[0, i - 1]) + abs(l2 - out[1, i - 1])
            swap = abs(l2 - out[0, i - 1]) + abs(l1 - out[1, i - 1])
            if swap < keep:
                l1, l2 = l2, l1
        out[0, i] = l1
        out[1, i] = l2
    return 0


@jit
def zoa_lobe_envelope(omega, lam, flutes, K_t, k_max, speeds, depth, freq):
    """Lower envelope of the ZOA lobes at given spindle speeds.

    Altintas & Budak (1995), critical depth and phase relations: each frequency sample of each eigenvalue branch with
    ``Re lam > 0`` gives a depth and, per lobe number k, a spindle speed. Consecutive samples of a
    branch form a segment of lobe k; every requested speed inside the segment's speed range gets
    the linearly interpolated depth, and the minimum over all segments is kept.

    Parameters
    ----------
    omega : (n,) float64
        Chatter frequencies, increasing [rad/s].
    lam : (2, n) complex128
        Eigenvalue branches of ``[alpha][G]`` [m/N].
    flutes : int
        Number of flutes N.
    K_t : float
        Tangential cutting coefficient [N/m^2].
    k_max : int
        Highest lobe number.
    speeds : (m,) float64
        Spindle speeds, increasing [rad/s].
    depth : (m,) float64
        In: +inf; out: the envelope [m] (+inf where no lobe reaches the speed).
    freq : (m,) float64
        Out: chatter frequency at the envelope [rad/s].
    """
    n = omega.shape[0]
    m = speeds.shape[0]
    for b in range(2):
        for k in range(k_max + 1):
            prev_ok = False
            s0 = 0.0
            d0 = 0.0
            w0 = 0.0
            for i in range(n):
                lr = lam[b, i].real
                if lr <= 0.0:
                    prev_ok = False
                    continue
                d1 = 2.0 * math.pi / (flutes * K_t * lr)
                eps = math.pi + 2.0 * math.atan2(lam[b, i].imag, lr)
                s1 = 2.0 * math.pi * omega[i] / (flutes * (eps + 2.0 * math.pi * k))
                w1 = omega[i]
                if prev_ok and s1 != s0:
                    lo = min(s0, s1)
                    hi = max(s0, s1)
                    j = np.searchsorted(speeds, lo)
                    while j < m and speeds[j] <= hi:
                        t = (speeds[j] - s0) / (s1 - s0)
                        dj = d0 + t * (d1 - d0)
                        if dj < depth[j]:
                            depth[j] = dj
                            freq[j] = w0 + t * (w1 - w0)
                        j += 1
                prev_ok = True
                s0 = s1
                d0 = d1
                w0 = w1
    return 0


@jit
def zoa_pitch_scan(omega, lam, pitch, K_t, speeds, depth, freq):
    """ZOA boundary per spindle speed for any flute spacing (variable pitch).

    Altintas, Engin & Budak (1999), characteristic equation in zero order: with tooth delays ``tau_j = p_j /
    Omega`` (``p_j`` the pitch angles) the characteristic equation is
    ``det([I] - a K_t / (4 pi) S [alpha][G]) = 0``, ``S = sum_j (1 - exp(-i omega tau_j))``; a real
    depth ``a = 1 / q`` exists where ``q = K_t S lam / (4 pi)`` is real and positive. The roots of
    ``Im q`` are bracketed on the frequency grid and interpolated linearly; ``q`` has no poles, so
    every sign change with ``Re q > 0`` is a root.

    Parameters
    ----------
    omega : (n,) float64
        Chatter frequencies, increasing [rad/s].
    lam : (2, n) complex128
        Eigenvalue branches of ``[alpha][G]`` [m/N].
    pitch : (N,) float64
        Pitch angles [rad].
    K_t : float
        Tangential cutting coefficient [N/m^2].
    speeds : (m,) float64
        Spindle speeds [rad/s].
    depth : (m,) float64
        In: +inf; out: the smallest critical depth [m].
    freq : (m,) float64
        Out: its chatter frequency [rad/s].
    """
    n = omega.shape[0]
    for s in range(speeds.shape[0]):
        for b in range(2):
            q0 = 0j
            for i in range(n):
                acc = 0j
                for p in range(pitch.shape[0]):
                    ph = omega[i] * pitch[p] / speeds[s]
                    acc += complex(1.0 - math.cos(ph), math.sin(ph))
                q1 = K_t * acc * lam[b, i] / (4.0 * math.pi)
                if i > 0 and (q0.imag <= 0.0) != (q1.imag <= 0.0):
                    t = q0.imag / (q0.imag - q1.imag)
                    qr = q0.real + t * (q1.real - q0.real)
                    if qr > 0.0:
                        a = 1.0 / qr
                        if a < depth[s]:
                            depth[s] = a
                            freq[s] = omega[i - 1] + t * (omega[i] - omega[i - 1])
                q0 = q1
    return 0


def warm() -> None:
    """Compile the kernels on tiny inputs."""
    w = np.array([1.0, 2.0, 3.0])
    g = np.array([1.0 + 1j, 2.0 - 1j, 0.5 + 0.1j])
    z = np.zeros(3, dtype=complex)
    lam = np.empty((2, 3), dtype=complex)
    zoa_eigenvalues(np.eye(2), g, z, z, g, lam)
    d = np.full(2, np.inf)
    f = np.zeros(2)
    zoa_lobe_envelope(w, lam, 2, 1.0, 1, np.array([1.0, 2.0]), d, f)
    zoa_pitch_scan(w, lam, np.array([np.pi, np.pi]), 1.0, np.array([1.0, 2.0]), d, f)
