"""m = 40 boundaries against the converged (m = 160) semi-discretization boundary.

The two-mode version of the classic single-mode benchmark (the same mode in x and in y) and
other immersions have no published boundary; here SDM and FDM at m = 40 are checked against
this package's SDM at m = 160, where the m = 40 error has fallen 16-fold (the convergence tests
beside this file show the rate). Flanks are left out as in tests/reference: where 100 rpm moves
the boundary by more than 0.5 mm, a difference of sub-step placement is magnified into depth.
"""

import functools

import numpy as np
import pytest

from solver import spec
from solver.stability import LobeOptions, compute_lobes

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


@functools.lru_cache(maxsize=None)
def _converged(aD, directions, milling):
    rpm = np.linspace(5000, 25000, 101)
    fine = compute_lobes(system(aD, directions, milling), rpm * 2 * np.pi / 60, 0.010, "sdm",
                         LobeOptions(discretization=160)).depth_limit
    return rpm, fine


CASES = [
    (0.05, ("x", "y"), "down"),  # the two-mode benchmark
    (1.0, ("x", "y"), "down"),
    (0.25, ("x",), "up"),
    (0.5, ("x", "y"), "down"),
    (0.1, ("x", "y"), "up"),
]


@pytest.mark.parametrize("method, order, cases", [
    ("sdm", 1, CASES),
    # FDM samples h(t) at the grid points (as published). Where h(t) jumps inside a step (the
    # entry of a down cut or the exit of an up cut at low immersion: a/D = 0.05 two-mode and
    # a/D = 0.1 up) this costs an O(dt) error that oscillates with the position of the jump in
    # its step, 3-12 % at m = 40: a property of the method, shown converging in
    # test_fdm.py::test_point_sampling_error_at_an_in_step_jump_falls_with_m
    ("fdm", 1, CASES[1:4]),
    ("fdm", 2, CASES[1:4]),
])
def test_two_mode_and_other_immersions_against_converged(method, order, cases):
    for aD, directions, milling in cases:
        rpm, fine = _converged(aD, directions, milling)
        r = compute_lobes(system(aD, directions, milling), rpm * 2 * np.pi / 60, 0.010, method,
                          LobeOptions(discretization=40, order=order))
        # flanks from the converged boundary itself, with the same 5 mm/krpm criterion as above;
        # islands do not arise in the smallest-depth boundary of a converged tracer
        slope = np.abs(np.gradient(fine * 1e3, rpm / 1e3))
        keep = np.isfinite(fine) & np.isfinite(r.depth_limit) & (slope < 5.0)
        assert keep.sum() >= 40, (aD, keep.sum())
        rel = np.abs(r.depth_limit[keep] / fine[keep] - 1)
        # 2 % median, 5 % at the 90th percentile: the m = 40 discretization error of a first-order method
        assert np.median(rel) < 0.02, (aD, milling, np.median(rel))
        assert np.percentile(rel, 90) < 0.05, (aD, milling, np.percentile(rel, 90))
