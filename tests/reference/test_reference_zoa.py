"""ZOA against the published zero-order code (Altintas & Budak 1995, eigenvalue form of Schmitz &
Smith, *Machining Dynamics*), run on the single-mode benchmark of Insperger & Stepan:
``data/ref_zoa_1dof_aD*.csv`` (lower envelope every 10 rpm, 5000-25000 rpm).

Benchmark: 2 flutes, down milling, K_t = 600 N/mm^2, K_r = 200 N/mm^2, one mode in x
(922 Hz, zeta = 0.011, k = 1 340 049.6 N/m), a/D = 0.05 and 1.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.stability import build_problem
from solver.stability.zoa import lobes_zoa

#: copies of the published files (provenance in data/README.md)
REFERENCE = Path(__file__).resolve().parent / "data"


def _read(name):
    with open(REFERENCE / name, newline="") as fh:
        rows = list(csv.DictReader(fh))
    rpm = np.array([float(r["rpm"]) for r in rows])
    depth = np.array([float(r["critical_depth_mm"]) if r["critical_depth_mm"] else np.nan for r in rows])
    freq = np.array([float(r["chatter_freq_hz"]) if r["chatter_freq_hz"] else np.nan for r in rows])
    return rpm, depth, freq


def _benchmark(a_over_d):
    s = spec.System.model_validate({
        "tool": {"diameter_mm": 10.0, "flutes": 2},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{"frequency_hz": 922.0, "damping_ratio": 0.011,
                               "stiffness_n_per_m": 1340049.6, "direction": "x"}]},
    })
    o = spec.Operation(radial_depth_mm=10.0 * a_over_d, feed_per_tooth_mm=0.1, milling="down")
    return build_problem(spec.system_to_si(s, o))


@pytest.mark.parametrize("a_over_d, name", [(0.05, "ref_zoa_1dof_aD0.05.csv"), (1.0, "ref_zoa_1dof_aD1.csv")])
def test_lower_envelope_and_chatter_frequency_match_the_published_code(a_over_d, name):
    rpm, depth, freq = _read(name)
    res = lobes_zoa(_benchmark(a_over_d), rpm * 2 * np.pi / 60, 0.05)
    got = res.depth_limit * 1e3
    assert np.array_equal(np.isfinite(got), np.isfinite(depth))
    rel = np.abs(got / depth - 1)
    # Both codes solve the same closed form and interpolate linearly along each lobe between
    # frequency samples; they differ only by their frequency grids. Away from the lobe flanks
    # that is invisible; on the near-vertical flanks, where the speed of a lobe changes fastest
    # with frequency, our 2000-point grid leaves up to ~0.4 % (the error falls as 1/points^2:
    # 9 % with 320 points, 0.07 % with 5000). Tolerances at the agreement achieved with a margin
    # of about 1.5x (a/D = 0.05 and 1: median 2.6e-6 and 2.3e-6, 99th percentile 3.9e-4 and
    # 4.9e-4, largest 1.8e-3 and 3.6e-3).
    assert np.median(rel) < 4e-6
    assert np.percentile(rel, 99) < 7.5e-4
    assert rel.max() < 5.5e-3
    # The chatter frequency of the envelope: same lobe, same frequency (median 5.6e-5 and
    # 4.4e-5 Hz apart), except at the few speeds where two lobes cross between samples and the
    # envelope jumps from one to the other (none of them 0.5 Hz apart here).
    df = np.abs(res.chatter_freq - freq)
    assert np.median(df) < 1e-4
    assert np.mean(df < 0.5) > 0.99
    # the minimum of the envelope (3e-6 and 2.1e-5 apart)
    assert np.min(got) == pytest.approx(np.min(depth), rel=3.5e-5)
