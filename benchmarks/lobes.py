"""Time-domain stability boundaries: solver time, and the ratio against a straightforward NumPy SDM.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/lobes.py`` (``./dev bench`` sets it).

Cases
- The two-mode benchmark (the Insperger-Stepan mode fn = 922 Hz, zeta = 0.011, k = 1.34e6 N/m,
  once in x and once in y; K_t = 600, K_r = 200 N/mm^2; 2 flutes, down milling), 200 speeds
  5000-25000 rpm, depths up to 10 mm, discretization 40, at a/D = 0.05 and a/D = 1:
  ``sdm`` and ``fdm`` (``elapsed``, best of 3 warm runs), and the baseline: a dense monodromy
  matrix per depth from scipy ``expm`` per step (the same exact step means, so equal accuracy),
  ``numpy.linalg.eigvals`` of it, a depth scan in steps of max_depth / 100 and bisection to the
  same relative accuracy per speed. The baseline runs on every 10th speed and its time is scaled
  by 10 (per-speed cost does not depend on the neighbours); the depths of both are compared on
  those speeds.
- A 20-mode system (tool modes in x and y, oblique workpiece modes): 200 speeds with ``krylov``,
  against ``fdm`` (the same map with dense step matrices) as its baseline.
- ZOA for 1000 speeds against a plain Python loop of the same algorithm (``lobes_zoa.py``).

Timings are wall-clock on whatever machine runs this; on a shared machine they are noisy.
"""

from __future__ import annotations

import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

from solver import spec  # noqa: E402
from solver.stability import LobeOptions, build_problem, compute_lobes  # noqa: E402
from solver.stability.dde import build_dde  # noqa: E402
from solver.stability.tracer import RTOL  # noqa: E402

from lobes_zoa import main as zoa_benchmark  # noqa: E402  (beside this script, on sys.path)

MODE = {"frequency_hz": 922.0, "damping_ratio": 0.011, "stiffness_n_per_m": 1340049.6}
RPM = np.linspace(5000, 25000, 200)
OMEGA = RPM * 2 * np.pi / 60
MAX_DEPTH = 0.010


def benchmark_system(aD, modes=None):
    modes = modes or [{**MODE, "direction": d} for d in ("x", "y")]
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 2},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": modes},
    })
    o = spec.Operation(radial_depth_mm=10.0 * aD, feed_per_tooth_mm=0.1, milling="down")
    return spec.system_to_si(s, o)


def twenty_modes():
    rng = np.random.default_rng(7)
    modes = []
    for f in np.geomspace(600, 4000, 8):
        for d in ("x", "y"):
            modes.append({"frequency_hz": float(f * rng.uniform(0.97, 1.03)), "damping_ratio": 0.02,
                          "stiffness_n_per_m": float(2e6 * (f / 600) ** 1.5), "direction": d})
    for f in (1500.0, 2100.0, 2900.0, 3700.0):
        ang = rng.uniform(0, np.pi)
        modes.append({"frequency_hz": f, "damping_ratio": 0.01, "stiffness_n_per_m": 3e7,
                      "direction": [math.cos(ang), math.sin(ang), 0.0]})
    return modes


# ------------------------------------------------------------------------- NumPy baseline SDM
class NumpySdm:
    """Straightforward first-order SDM: dense (2n + n m) monodromy matrix per depth."""

    def __init__(self, system, m):
        self.dde = build_dde(build_problem(system), m, max_depth=MAX_DEPTH)
        self.dir = self.dde.directional(0.0, True)

    def radius(self, omega, b):
        d = self.dde
        n2, p, m = 2 * d.n, d.p, d.steps
        N = n2 + p * m
        dt = d.period(omega) / m
        Phi = np.eye(N)
        for k in range(m):
            A = d.A0 + b * d.E @ (self.dir.Wc[k] @ d.L)
            aug = np.zeros((n2 + 2 * p, n2 + 2 * p))
            aug[:n2, :n2] = A * dt
            aug[:n2, n2:n2 + p] = d.E * dt
            aug[n2:n2 + p, n2 + p:] = np.eye(p)
            ex = scipy.linalg.expm(aug)
            P, W0, W1 = ex[:n2, :n2], ex[:n2, n2:n2 + p], ex[:n2, n2 + p:]
            Dk = np.zeros((N, N))
            Dk[:n2, :n2] = P
            Wk = self.dir.Wc[k]
            Dk[:n2, N - p:] = -b * (W0 - W1) @ Wk  # w_{k-m}
            Dk[:n2, N - 2 * p:N - p] += -b * W1 @ Wk  # w_{k-m+1}
            Dk[n2:n2 + p, :n2] = d.L  # w_k from x_k
            Dk[n2 + p:, n2:N - p] = np.eye(p * (m - 1))  # shift the history
            Phi = Dk @ Phi
        return np.abs(np.linalg.eigvals(Phi)).max()

    def critical_depth(self, omega):
        step = MAX_DEPTH / 100
        lo, hi = 0.0, step
        while self.radius(omega, hi) < 1.0:
            lo, hi = hi, hi + step
            if hi > MAX_DEPTH:
                return math.nan
        while hi - lo > RTOL * hi:
            mid = 0.5 * (lo + hi)
            if self.radius(omega, mid) < 1.0:
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)


def best_of(fn, runs=3):
    out, best = None, math.inf
    for _ in range(runs):
        out = fn()
        best = min(best, out.elapsed)
    return out, best


def main():
    compute_lobes(benchmark_system(1.0), OMEGA[:3], MAX_DEPTH, "sdm", LobeOptions())  # warm-up
    print(f"{'case':34s} {'solver s':>9s} {'baseline s':>11s} {'ratio':>7s} {'max |rel diff|':>15s}")
    for aD in (0.05, 1.0):
        system = benchmark_system(aD)
        sdm, t_sdm = best_of(lambda: compute_lobes(system, OMEGA, MAX_DEPTH, "sdm", LobeOptions(discretization=40)))
        fdm, t_fdm = best_of(lambda: compute_lobes(system, OMEGA, MAX_DEPTH, "fdm", LobeOptions(discretization=40)))
        base = NumpySdm(system, 40)
        sub = np.arange(0, RPM.size, 10)
        t0 = time.perf_counter()
        ref = np.array([base.critical_depth(OMEGA[i]) for i in sub])
        t_base = (time.perf_counter() - t0) * RPM.size / sub.size
        both = np.isfinite(ref) & np.isfinite(sdm.depth_limit[sub])
        same_nan = np.array_equal(np.isnan(ref), np.isnan(sdm.depth_limit[sub]))
        diff = np.max(np.abs(sdm.depth_limit[sub][both] / ref[both] - 1))
        print(f"{f'two-mode a/D={aD:g} sdm m=40 (200 speeds)':34s} {t_sdm:9.3f} {t_base:11.2f} "
              f"{t_base / t_sdm:7.1f} {diff:15.2e}{'' if same_nan else '  (stable sets differ!)'}")
        print(f"{f'two-mode a/D={aD:g} fdm m=40 (200 speeds)':34s} {t_fdm:9.3f}")
    many = benchmark_system(0.5, twenty_modes())
    compute_lobes(many, OMEGA[:2], MAX_DEPTH, "krylov", LobeOptions())  # warm-up
    kry, t_kry = best_of(lambda: compute_lobes(many, OMEGA, MAX_DEPTH, "krylov", LobeOptions()), runs=2)
    # the same first-order FDM map with dense step matrices (O(n^3) per step) as the baseline
    fdm, t_fdm = best_of(lambda: compute_lobes(many, OMEGA, MAX_DEPTH, "fdm", LobeOptions()), runs=1)
    both = np.isfinite(kry.depth_limit) & np.isfinite(fdm.depth_limit)
    diff = np.median(np.abs(kry.depth_limit[both] / fdm.depth_limit[both] - 1))
    print(f"{'20 modes a/D=0.5 krylov (200 sp.)':34s} {t_kry:9.3f} {t_fdm:11.2f} {t_fdm / t_kry:7.1f} "
          f"{diff:15.2e}   (baseline: dense fdm; median |rel diff|)")
    print()
    zoa_benchmark()


if __name__ == "__main__":
    main()
