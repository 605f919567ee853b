"""Diagnosis of a campaign against the cost of one nominal prediction.

A diagnosis fits every candidate effect (dozens of likelihood evaluations, each a zero-order
boundary per operating condition), cross-validates the best of each (five refits), and computes
the before/after boundaries for the chart. Its cost is measured against one nominal prediction
of every cut of the same campaign (one ZOA boundary per condition at the cuts' speeds), the unit
the fits are made of, timed in the same run:

1. the synthetic workpiece-mode campaign of the tests (132 label cuts, two variants);
2. the bundled seed-paper campaign (104 label-only cuts, two temperatures).

Timings are wall-clock medians of repeated runs after a warm-up; on a shared 2-core machine they
are noisy.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/diagnose.py
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "solver" / "diagnose"))

from _diagnose_kit import SEED_CAMPAIGN, workpiece_campaign  # noqa: E402

from solver.diagnose import diagnose  # noqa: E402
from solver.diagnose.likelihood import ModelState, Predictor  # noqa: E402
from solver.diagnose.observations import observe  # noqa: E402
from solver.io import read_campaign  # noqa: E402


def median_time(func, repeat: int = 5) -> float:
    func()  # warm-up: numba compilation, imports
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        func()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def nominal_prediction(data):
    """One prediction of every cut by the nominal model, no cache (a fresh predictor per call)."""
    obs = observe(data, [])
    state = ModelState(data.campaign.model.system.model_dump(mode="json"))

    def run():
        Predictor(obs, max(10e-3, 4 * max(o.depth for o in obs))).predict(state)

    return run, len({o.condition for o in obs})


def main() -> None:
    for name, data in (("synthetic workpiece-mode campaign", workpiece_campaign()),
                       ("seed-paper campaign", read_campaign(SEED_CAMPAIGN))):
        run, conditions = nominal_prediction(data)
        t_pred = median_time(run, repeat=20)
        evaluations = []

        def full():
            report = diagnose(data)
            evaluations.append(report)

        t_diag = median_time(full, repeat=3)
        r = evaluations[-1]
        print(f"{name}: {len(data.campaign.cuts)} cuts, {conditions} conditions, selected {r.selected}")
        print(f"  one nominal prediction  {t_pred * 1e3:8.1f} ms")
        print(f"  diagnosis               {t_diag * 1e3:8.1f} ms   ({t_diag / t_pred:.0f} x one prediction)")


if __name__ == "__main__":
    main()
