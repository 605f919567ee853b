"""Independent lobe methods agree where theory says they must.

- Slotting with three or more uniformly spaced flutes: the directional matrix is constant in time
  (sum of sin 2phi_j and cos 2phi_j over the flutes vanishes), so the zero-order approximation is
  exact and every method must give the same boundary.
- Low radial immersion (a/D = 0.05): the flip (period-doubling) lobes that ZOA misses are found by
  the multi-frequency solution and by both time-domain methods alike.
"""

import numpy as np
import pytest

from solver import spec
from solver.stability import LobeOptions, compute_lobes

MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}


def _system(flutes, radial_mm, diameter_mm=10.0, directions=("x", "y")):
    s = spec.System.model_validate({
        "tool": {"diameter_mm": diameter_mm, "flutes": flutes},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{**MODE, "direction": d} for d in directions]},
    })
    o = spec.Operation(radial_depth_mm=radial_mm, feed_per_tooth_mm=0.1, milling="down")
    return spec.system_to_si(s, o)


def _rad(rpm):
    return np.asarray(rpm, dtype=float) * 2 * np.pi / 60


def test_all_methods_agree_for_slotting_with_four_flutes():
    system = _system(4, 10.0)
    omega = _rad(np.linspace(4000, 12000, 41))
    opts = LobeOptions(discretization=40)
    zoa = compute_lobes(system, omega, 0.02, "zoa", opts)
    for method in ("multifrequency", "sdm", "fdm"):
        other = compute_lobes(system, omega, 0.02, method, opts)
        both = np.isfinite(zoa.depth_limit) & np.isfinite(other.depth_limit)
        assert both.sum() > 30
        rel = np.abs(other.depth_limit[both] / zoa.depth_limit[both] - 1)
        # ZOA is exact here; SDM/FDM at m = 40 carry an O(dt^2) discretization error of < 1 %,
        # and lobe intersections (kinks) are resolved on the same speeds by all methods
        assert np.median(rel) < 0.01, method
        assert np.percentile(rel, 90) < 0.03, method
        # the chatter frequency follows from the same critical multiplier
        fz, fo = zoa.chatter_freq[both], other.chatter_freq[both]
        assert np.median(np.abs(fo - fz)) < 5.0, method


def test_flip_lobes_at_low_immersion_agree_between_multifrequency_sdm_and_fdm():
    system = _system(2, 0.5, directions=("x",))
    omega = _rad(np.linspace(5000, 25000, 101))
    opts = LobeOptions(discretization=60)
    sdm = compute_lobes(system, omega, 0.01, "sdm", opts)
    fdm = compute_lobes(system, omega, 0.01, "fdm", LobeOptions(discretization=60, order=2))
    mf = compute_lobes(system, omega, 0.01, "multifrequency", opts)
    flip = np.array([b == "flip" for b in sdm.bifurcation])
    assert flip.sum() >= 10  # the flip lobes exist at a/D = 0.05 (Insperger et al. 2003)
    zoa = compute_lobes(system, omega, 0.01, "zoa", opts)
    # ZOA misses them: its envelope lies clearly above the flip lobes somewhere
    assert np.nanmax(zoa.depth_limit[flip] / sdm.depth_limit[flip]) > 1.3
    for other in (fdm, mf):
        ok = flip & np.isfinite(other.depth_limit)
        rel = np.abs(other.depth_limit[ok] / sdm.depth_limit[ok] - 1)
        # away from the flanks the methods agree to a few percent (discretization m = 60)
        assert np.median(rel) < 0.03, other.method
        agree = np.array([b == "flip" for b in other.bifurcation])[ok]
        assert agree.mean() > 0.8, other.method
