"""Identification of a campaign: what the predicted stability boundary costs, and the multi-body
modal export against a direct harmonic solve.

1. ``solve_identification`` on the bundled seed-paper campaign (104 label-only cuts, two
   temperatures), which is the ZOA prediction alone (two conditions x ~230 speeds), against
   reading the campaign (baseline in the same run).
2. A synthetic campaign with FRFs and 12 force recordings (modal fit, classification,
   coefficients, prediction) with and without the prediction.
3. ``MultibodyModel.modes`` of the seed machine (state-space eigenproblem, 84 states) against the
   direct receptance at 4000 frequencies (``frf``), the baseline it replaces for lobe methods.

Timings are wall-clock medians of repeated runs after a warm-up; on a shared 2-core machine they
are noisy.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/identify.py
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from solver.dynamics.multibody import TOOL_TIP, seed_machine  # noqa: E402
from solver.identify.report import solve_identification  # noqa: E402
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign  # noqa: E402
from solver.io import read_campaign  # noqa: E402
from solver.model import ModalSet  # noqa: E402

SEED = Path(__file__).resolve().parents[1] / "tests" / "data" / "seed-paper-stability"


def median_time(func, repeat: int = 5) -> float:
    func()  # warm-up: numba compilation, imports
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def synthetic():
    modes = ModalSet(2 * np.pi * np.array([2834.0, 2950.0]), np.array([0.03, 0.03]), np.array([1e7, 1.2e7]),
                     np.eye(3)[:2])
    cuts = tuple(SyntheticCut(f"c{i}", 15000 + 400 * i, 0.5 + 0.1 * (i % 3), 0.05 + 0.05 * (i % 4))
                 for i in range(12))
    return make_campaign(SyntheticTruth(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]),
                                        cuts=cuts, revolutions=40))


def main() -> None:
    seed = read_campaign(SEED)
    with_p = median_time(lambda: solve_identification(seed))
    reading = median_time(lambda: read_campaign(SEED))
    print(f"seed campaign (104 cuts, labels only): ZOA prediction {with_p * 1e3:8.1f} ms, "
          f"reading the campaign {reading * 1e3:8.1f} ms, ratio {with_p / reading:6.1f}")

    syn = synthetic()
    with_p = median_time(lambda: solve_identification(syn), repeat=3)
    without = median_time(lambda: solve_identification(syn, lobe_method=None), repeat=3)
    print(f"synthetic campaign (2 FRFs, 12 recordings): with prediction {with_p * 1e3:8.1f} ms, "
          f"without {without * 1e3:8.1f} ms, ratio {with_p / without:6.2f}")

    mdl = seed_machine()
    freq = np.linspace(20.0, 5000.0, 4000)
    t_modes = median_time(lambda: mdl.modes(*TOOL_TIP, f_max=6000.0))
    t_frf = median_time(lambda: mdl.frf(*TOOL_TIP, freq), repeat=3)
    print(f"seed machine: modal export {t_modes * 1e3:8.2f} ms, direct receptance at 4000 lines "
          f"{t_frf * 1e3:8.1f} ms, ratio {t_frf / t_modes:6.1f}")


if __name__ == "__main__":
    main()
