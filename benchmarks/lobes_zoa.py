"""ZOA lobes for 1000 spindle speeds: the compiled path against a plain Python loop.

Target: under 20 ms for 1000 speeds (benchmark system: 2 flutes, a/D = 0.05, one 922 Hz mode).
The baseline runs the same algorithm (eigenvalues of [alpha][G] on the same frequency grid, each
lobe's segments interpolated onto the speeds) as plain Python loops in the same process.
Timings are wall-clock medians; on a shared machine they are noisy.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/lobes_zoa.py
"""

from __future__ import annotations

import cmath
import math
import os
import statistics
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver import spec  # noqa: E402
from solver.stability import build_problem  # noqa: E402
from solver.stability.frf import directional_matrix, receptance_of  # noqa: E402
from solver.stability.zoa import lobes_zoa  # noqa: E402

SPEEDS = 1000
TARGET_S = 0.020


def benchmark_problem():
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 2},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{"frequency_hz": 922.0, "damping_ratio": 0.011,
                               "stiffness_n_per_m": 1340049.6, "direction": "x"}]},
    })
    o = spec.Operation(radial_depth_mm=0.5, feed_per_tooth_mm=0.1, milling="down")
    return build_problem(spec.system_to_si(s, o))


def python_loop_zoa(problem, speeds, max_depth):
    """The same zero-order algorithm in plain Python (lists, cmath, nested loops)."""
    rec = receptance_of(problem)
    omega = [float(w) for w in rec.grid]
    g = rec.at(rec.grid).tolist()
    al = directional_matrix(problem.entry, problem.exit, problem.K_r / problem.K_t).tolist()
    N, K_t = problem.flutes, problem.K_t
    branches = ([], [])
    for i, gi in enumerate(g):
        m00 = al[0][0] * gi[0][0] + al[0][1] * gi[1][0]
        m01 = al[0][0] * gi[0][1] + al[0][1] * gi[1][1]
        m10 = al[1][0] * gi[0][0] + al[1][1] * gi[1][0]
        m11 = al[1][0] * gi[0][1] + al[1][1] * gi[1][1]
        h = 0.5 * (m00 + m11)
        d = cmath.sqrt(0.25 * (m00 - m11) ** 2 + m01 * m10)
        l1, l2 = h + d, h - d
        if i and abs(l2 - branches[0][-1]) + abs(l1 - branches[1][-1]) < abs(l1 - branches[0][-1]) + abs(l2 - branches[1][-1]):
            l1, l2 = l2, l1
        branches[0].append(l1)
        branches[1].append(l2)
    speeds = sorted(float(s) for s in speeds)
    depth = [math.inf] * len(speeds)
    k_max = int(omega[-1] / (N * speeds[0])) + 1
    for lam in branches:
        for k in range(k_max + 1):
            prev = None
            for w, l in zip(omega, lam):
                if l.real <= 0:
                    prev = None
                    continue
                a = 2 * math.pi / (N * K_t * l.real)
                eps = math.pi + 2 * math.atan2(l.imag, l.real)
                s = 2 * math.pi * w / (N * (eps + 2 * math.pi * k))
                if prev is not None and s != prev[0]:
                    lo, hi = min(s, prev[0]), max(s, prev[0])
                    for j, sj in enumerate(speeds):
                        if lo <= sj <= hi:
                            t = (sj - prev[0]) / (s - prev[0])
                            depth[j] = min(depth[j], prev[1] + t * (a - prev[1]))
                prev = (s, a)
    return [d if d <= max_depth else math.nan for d in depth]


def timed(func, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = func()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    problem = benchmark_problem()
    speeds = np.linspace(5000, 25000, SPEEDS) * 2 * np.pi / 60
    lobes_zoa(problem, speeds, 0.01)  # warm up: load the compiled kernels
    fast, res = timed(lambda: lobes_zoa(problem, speeds, 0.01), 20)
    slow, base = timed(lambda: python_loop_zoa(problem, speeds, 0.01), 1)
    agree = np.nanmax(np.abs(np.asarray(base) / res.depth_limit - 1))
    print(f"zoa, {SPEEDS} speeds: {fast * 1e3:.2f} ms (target < {TARGET_S * 1e3:.0f} ms: "
          f"{'met' if fast < TARGET_S else 'MISSED'})")
    print(f"plain Python loop baseline: {slow * 1e3:.0f} ms; speed-up x{slow / fast:.0f}")
    print(f"largest relative difference between the two: {agree:.1e}")


if __name__ == "__main__":
    main()
