"""Exact stability boundary of the constant-coefficient slot (shared by the SDM and FDM tests)."""

from __future__ import annotations

import numpy as np

#: the benchmark mode (Insperger & Stepan): 922 Hz [rad/s]
WN = 2 * np.pi * 922.0


def analytic_slot_boundary(rpm, flutes=4, kr=1 / 3.0, Kt=6e8, k=1340049.6, zeta=0.011):
    """Exact boundary [m] of the 1-DOF slot with >= 4 even flutes: h(t) = K_r constant.

    x'' + 2 zeta wn x' + wn^2 x = -(b K_r / m)(x - x(t - tau)) has the classic D-subdivision
    solution b = -1 / (2 K_r Re G(i w)), tau = (theta + 2 pi j) / w along each lobe j; the lower
    envelope of the lobes at the speeds ``rpm`` [rev/min].
    """
    w = np.linspace(WN * 1.0001, WN * 1.6, 40001)
    G = 1.0 / (k * (1 - (w / WN) ** 2 + 2j * zeta * w / WN))
    b = -1.0 / (2 * kr * Kt * G.real)
    c = kr * Kt * b * np.abs(G) ** 2
    theta = np.mod(np.arctan2(G.imag / c, 1 + G.real / c), 2 * np.pi)
    env = np.full(np.size(rpm), np.inf)
    for j in range(40):
        n_rpm = 60.0 / (flutes * (theta + 2 * np.pi * j) / w)
        order = np.argsort(n_rpm)
        inside = (rpm >= n_rpm.min()) & (rpm <= n_rpm.max())
        env[inside] = np.minimum(env[inside], np.interp(rpm[inside], n_rpm[order], b[order]))
    return env
