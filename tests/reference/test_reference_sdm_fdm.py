"""SDM and FDM against the published codes on the classic single-mode milling benchmark.

Reference: data/ beside this file (copies of the published results; README.md there): boundaries computed by the published MATLAB
codes of the updated semi-discretization (Insperger & Stepan 2004) and of the first-order
full-discretization (Ding et al. 2010), run unchanged in GNU Octave, with discretization m = 40.
The same m is used here. (The two-mode benchmark and other immersions, which have no published
boundary, are checked against converged boundaries in tests/solver/stability/test_against_converged.py.)

Which speeds are compared (the reference grid steps 100 rpm and 0.05 mm):
- ``n_transitions == 1``: no stability island above the first loss of stability (with islands
  the grid's first unstable depth and the interpolated crossing need not belong to one lobe);
- ``|slope_mm_per_krpm| < 5``: away from steep lobe flanks, where 100 rpm of speed moves the
  boundary by more than 0.5 mm, i.e. by > 10 % for typical depths here, and any difference of
  grid resolution or sub-step placement of the entry angle is magnified into a depth difference;
- the reference's stable-to-10-mm speeds must be stable here too and vice versa, except on flanks.
"""

from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.stability import LobeOptions, build_problem, compute_lobes
from solver.stability.dde import Directional, time_domain_lobes
from solver.stability.sdm import SdmEngine

#: copies of the published files (provenance in data/README.md)
REF = Path(__file__).resolve().parent / "data"
MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}


def system(aD, directions=("x",), milling="down"):
    # m = 0.03993 kg, k = m wn^2; Kt = 6e8, Kn = Kr = 2e8 N/m^2; 2 flutes
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 2},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{**MODE, "direction": d} for d in directions]},
    })
    o = spec.Operation(radial_depth_mm=10.0 * aD, feed_per_tooth_mm=0.1, milling=milling)
    return spec.system_to_si(s, o)


def load(name):
    return np.genfromtxt(REF / name, delimiter=",", names=True)


# Tolerances at the agreement achieved (median, 90th percentile of |ours / published - 1|), with
# a margin of about 1.5x for the floating-point and platform differences of the published runs:
# - FDM, a/D = 0.05: the same point sampling as the published code, observed 2.7e-6 / 5.1e-5
#   (largest 3e-4, the reference interpolating |mu| = 1 between its 0.05 mm depth steps);
# - FDM, a/D = 1: observed 0.8 % / 1.5 %, the published code's coarser entry-angle placement;
# - SDM, a/D = 0.05: observed 0.8 % / 1.8 %, a different discretization (the zeroth-order SDM
#   with 20-point step sums), reproduced exactly by test_published_sdm_discretization.
@pytest.mark.parametrize(
    "name, method, aD, median_tol, p90_tol",
    [
        ("ref_sdm_1dof_aD0.05.csv", "sdm", 0.05, 0.012, 0.025),
        ("ref_fdm_1dof_aD0.05.csv", "fdm", 0.05, 4e-6, 8e-5),
        ("ref_fdm_1dof_aD1.csv", "fdm", 1.0, 0.012, 0.025),
    ],
)
def test_published_boundary(name, method, aD, median_tol, p90_tol):
    ref = load(name)
    omega = ref["rpm"] * 2 * np.pi / 60
    r = compute_lobes(system(aD), omega, 0.010, method, LobeOptions(discretization=40))
    mine = r.depth_limit * 1e3
    theirs = ref["critical_depth_mm"]
    flank = np.abs(ref["slope_mm_per_krpm"]) >= 5.0
    np.testing.assert_array_equal(np.isnan(mine)[~flank], np.isnan(theirs)[~flank])
    keep = (ref["n_transitions"] == 1) & ~flank & np.isfinite(theirs)
    assert keep.sum() > 120  # most of the 201 speeds take part
    rel = np.abs(mine[keep] / theirs[keep] - 1)
    assert np.median(rel) < median_tol
    assert np.percentile(rel, 90) < p90_tol


class _PublishedSdm(SdmEngine):
    """The discretization of the published SDM code, on this package's step machinery.

    That code is the zeroth-order semi-discretization (Insperger & Stepan 2002): over each step
    the delayed state is the constant (x_{k-m} + x_{k-m+1}) / 2, so its step map is
    x_{k+1} = P x_k + (1/2) R (x_{k-m} + x_{k-m+1}) with R = int exp(A (dt - s)) ds B, and the
    step mean of h(t) is a 20-point sum at the right ends of 20 sub-intervals. Here the first
    is R0 + R1 of the first-order map (their sum), split equally; the second replaces the exact
    step means of the directional matrices.
    """

    def __init__(self, dde, **kwargs):
        super().__init__(dde, **kwargs)
        M, N = dde.steps, dde.flute_angles.size
        dtheta = dde.period_angle / M
        sub = np.arange(1, 21) / 20.0
        W = np.zeros((M, 1, 2, 2))
        for k in range(M):
            for j in range(N):
                phi = np.mod((k + sub) * dtheta + 2 * np.pi * j / N, 2 * np.pi)
                g = (phi >= dde.entry) & (phi <= dde.exit)
                sn, cs = np.sin(phi), np.cos(phi)
                ss, sc, cc = (g * sn * sn).mean(), (g * sn * cs).mean(), (g * cs * cs).mean()
                kr = dde.kr
                W[k, 0] += [[-sc - kr * ss, -cc - kr * sc], [ss - kr * sc, sc - kr * cc]]
        R = dde.reduce
        Wd = np.ascontiguousarray(dde.K_t * np.einsum("ia,kdab,jb->kdij", R, W, R))
        self._fixed = Directional(Wc=np.ascontiguousarray(Wd.sum(axis=1)),
                                  Pn=np.zeros((M, dde.p, dde.p)), Wd=Wd,
                                  cut=np.abs(W).sum(axis=(1, 2, 3)) > 0)

    def assemble(self, depth):
        super().assemble(depth)
        half = 0.5 * (self.maps.R0 + self.maps.R1)
        self.maps.R0[:] = half
        self.maps.R1[:] = half


def test_published_sdm_discretization():
    # Why this package's SDM sits ~0.8 % below the published boundary at a/D = 0.05: with the
    # published discretization emulated on the same machinery the boundary matches it to 3e-4
    # (the reference interpolates |mu| = 1 between 0.05 mm depth steps). Of the offset, about
    # 0.5 % is the zeroth- against the first-order delayed term (the published zeroth-order SDM
    # with exact step means: median -0.5 %), the rest the 20-point sums of h(t) (first order
    # with the 20-point sums: median -0.3 %); tau = m dt is exact for uniform pitch, no rounding.
    ref = load("ref_sdm_1dof_aD0.05.csv")
    omega = ref["rpm"] * 2 * np.pi / 60
    keep = ((ref["n_transitions"] == 1) & (np.abs(ref["slope_mm_per_krpm"]) < 5.0)
            & np.isfinite(ref["critical_depth_mm"]))
    r = time_domain_lobes("sdm", build_problem(system(0.05)), omega, 0.010,
                          LobeOptions(discretization=40), None, _PublishedSdm)
    rel = np.abs(r.depth_limit[keep] * 1e3 / ref["critical_depth_mm"][keep] - 1)
    assert keep.sum() > 120
    assert np.max(rel) < 1e-3
    # and this package's first-order SDM is the more accurate of the two: against the m = 320
    # boundary on every 8th of these speeds, 0.5 % median (2.7 % max) where the published
    # discretization is 1.1 % (5.5 %) off
    fine = compute_lobes(system(0.05), omega[keep][::8], 0.010, "sdm",
                         LobeOptions(discretization=320)).depth_limit
    ours = compute_lobes(system(0.05), omega[keep][::8], 0.010, "sdm",
                         LobeOptions(discretization=40)).depth_limit
    published = r.depth_limit[keep][::8]
    assert np.median(np.abs(ours / fine - 1)) < np.median(np.abs(published / fine - 1))
