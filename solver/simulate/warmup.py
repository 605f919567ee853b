"""Warm-up of the time-domain kernels: one tiny cut through :func:`simulate_cut`.

The kernels in :mod:`solver.kernels.simulate` take many typed arrays; driving them through the
simulator on a four-revolution cut compiles (or loads from numba's cache) exactly the
specialisations that jobs use. It lives here, not in ``solver/kernels/``, because the kernels do
not import the rest of the solver.
"""

from __future__ import annotations

import numpy as np

from ..model import Cut, CutLaw, MillingSystem, ModalSet, Tool
from .core import simulate_cut


def warm() -> None:
    """Compile (or load from cache) the simulation kernels on a tiny cut."""
    modes = ModalSet(np.array([2 * np.pi * 1000.0]), np.array([0.02]), np.array([1e7]),
                     np.array([[1.0, 0.0, 0.0]]))
    system = MillingSystem(
        tool=Tool(diameter=0.01, flutes=2, helix=0.0, pitch=np.full(2, np.pi)),
        law=CutLaw(K_t=6e8, K_r=2e8),
        machine=modes,
        workpiece=modes,
        cut=Cut(radial_depth=0.005, feed_per_tooth=1e-4, down_milling=True),
    )
    simulate_cut(system, 2 * np.pi * 10000 / 60, 1e-3, revolutions=4, sample_rate=20000.0)
