"""The stable/chatter transition of the simulation against the semi-discretization boundary
(Insperger & Stepan 2004), a second, independent method on the same linearised model: at each
speed the simulation must be stable 5 % below the SDM limit and chatter 5 % above it.

SDM is run with 200 intervals per tooth period, where it has converged to well under 1 % on these
systems (the published m = 40 boundary of tests/reference/data/ is several percent high at
a/D = 0.05, as its README warns). Speeds on steep lobe flanks, where 0.5 % in speed moves the limit
by more than 3 %, are left out: there a small difference in the effective delay of the two
discretisations would decide, not the depth. Twelve speeds per system, spread over the range.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import Cut, CutLaw, MillingSystem, Tool
from solver.simulate import simulate_cut
from solver.stability import LobeOptions, compute_lobes

from _simulate_kit import benchmark_system, modes, rpm

SDM = LobeOptions(discretization=200)


def two_mode_system() -> MillingSystem:
    return MillingSystem(
        tool=Tool(diameter=0.016, flutes=3, helix=0.0, pitch=np.full(3, 2 * np.pi / 3)),
        law=CutLaw(K_t=7e8, K_r=2.1e8),
        machine=modes((900.0, 0.02, 2.0e6, (1, 0, 0)), (1150.0, 0.03, 3.0e6, (0, 1, 0))),
        workpiece=None,
        cut=Cut(radial_depth=0.008, feed_per_tooth=1e-4, down_milling=True),
    )


def _flat_speeds(system, candidates):
    om = np.array([rpm(n) for n in candidates])
    a = compute_lobes(system, om, 0.02, "sdm", SDM).depth_limit
    lo = compute_lobes(system, om * 0.995, 0.02, "sdm", SDM).depth_limit
    hi = compute_lobes(system, om * 1.005, 0.02, "sdm", SDM).depth_limit
    flat = np.flatnonzero(np.isfinite(a) & (np.abs(lo - a) < 0.03 * a) & (np.abs(hi - a) < 0.03 * a))
    pick = flat[np.unique(np.linspace(0, flat.size - 1, min(12, flat.size)).round().astype(int))]
    return om[pick], a[pick]


@pytest.mark.parametrize("name, system", [
    ("benchmark a/D=0.05", benchmark_system(0.05)),
    ("two modes, half immersion", two_mode_system()),
])
def test_transition_agrees_with_sdm_within_5_percent(name, system):
    om, limit = _flat_speeds(system, np.linspace(5000, 25000, 41))
    assert om.size >= 10, f"{name}: only {om.size} speeds away from steep flanks"
    wrong = []
    for w, a in zip(om, limit):
        below = simulate_cut(system, w, 0.95 * a, revolutions=150, surface="angular")
        above = simulate_cut(system, w, 1.05 * a, revolutions=150, surface="angular")
        if not below.stable or above.stable:
            wrong.append((round(w * 30 / np.pi), a * 1e3, below.stable, above.stable))
    assert not wrong, f"{name}: (rpm, SDM limit mm, stable at 0.95, stable at 1.05): {wrong}"
