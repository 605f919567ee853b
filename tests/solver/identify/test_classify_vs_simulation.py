"""The ratio criterion on recorded forces against the simulator's own growth indicator, and the
force sign convention of recordings, synthetic campaigns and the simulator.

Classification: cuts are simulated with :func:`solver.simulate.simulate_cut` (with a
dynamometer model: resonance, noise, 16-bit quantisation) at six speeds and at depths from well
below to well above the semi-discretization boundary, framed as dynamometer recordings (idle
time, amplifier offset and drift) and put into a campaign; ``solve_identification`` classifies
them from Fx, Fy exactly as it classifies a measured campaign. The reference is independent of the
force spectrum: the once-per-tooth (Poincare) samples of the simulated relative displacement,
which converge for a stable cut and do not for chatter (Insperger & Stepan).

"Away from the boundary" means a depth outside +-15 % of the SDM limit: closer to it the
once-per-tooth deviations change by only a few per cent over the run and either verdict can be
slow to settle, which is the criterion's known grey zone, not an error of either indicator. The
runs are 300 revolutions: 1.2 times the limit, chatter grows by about 1 % per tooth period, and in
much shorter runs it is still too small in the force spectrum while the growth indicator already
sees it (a real recording of a cut lasts seconds, longer than these).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.identify.coefficients import mean_force_design, rigid_cut_forces
from solver.identify.report import solve_identification
from solver.identify.synthetic import (
    SyntheticCut,
    SyntheticTruth,
    make_campaign,
    recording_from_simulation,
)
from solver.identify.windows import remove_baseline, steady_window
from solver.io.campaign import CampaignData
from solver.io.models import Campaign, CutEntry, NominalModel, SignalsEntry
from solver.model import Cut, CutLaw, MillingSystem, ModalSet, Tool
from solver.simulate import SensorModel, growth_indicator, simulate_cut
from solver.simulate.core import CONVERGED_FRACTION, GROWTH_THRESHOLD
from solver.stability import LobeOptions, compute_lobes

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"
#: SDM with 100 intervals per tooth period: converged to well under 1 % on these systems, far
#: inside the +-15 % band that separates the cuts judged from the boundary
SDM = LobeOptions(discretization=100)
#: depths as multiples of the SDM limit, all at least 15 % away from it
DEPTH_FACTORS = (0.3, 0.55, 0.8, 1.2, 1.45, 1.8)
REVOLUTIONS = 300
#: once-per-tooth deviations that stay above this fraction of the feed at the end of the run have
#: not converged (stable cuts end at 1e-7 of the feed or below, limit cycles at 0.1-2 times it)
UNCONVERGED_FRACTION = 1e-3
SAMPLE_RATE = 50_000.0


def _seed_system() -> tuple[spec.System, spec.Operation]:
    req = json.loads((EXAMPLES / "lobes_seed_paper.json").read_text())
    return spec.System.model_validate(req["system"]), spec.Operation.model_validate(req["operation"])


def _benchmark_system(radial_mm: float) -> tuple[spec.System, spec.Operation]:
    system = spec.System.model_validate({
        "tool": {"diameter_mm": 20.0, "flutes": 2},
        "cutting": {"kt_n_per_mm2": 600.0, "kr_n_per_mm2": 200.0},
        "machine": {"modes": [{"frequency_hz": 922.0, "damping_ratio": 0.011,
                               "stiffness_n_per_m": 1340049.6, "direction": "x"}]},
    })
    return system, spec.Operation(radial_depth_mm=radial_mm, feed_per_tooth_mm=0.1, milling="down")


CASES = {
    # the seed paper's set-up: one-flute slotting, 2834 Hz machine mode in x and y
    "seed slot": (_seed_system, np.linspace(15800, 19800, 6),
                  SensorModel(resonance=3500.0, damping_ratio=0.05, noise=0.3, full_scale=2000.0, seed=1)),
    # the 922 Hz benchmark at a/D = 0.05 (flip and Hopf lobes) and in a slot (Hopf)
    "benchmark a/D=0.05": (lambda: _benchmark_system(1.0), np.linspace(6000, 24000, 6),
                           SensorModel(resonance=3500.0, damping_ratio=0.05, noise=0.1, full_scale=500.0, seed=2)),
    "benchmark slot": (lambda: _benchmark_system(20.0), np.linspace(6000, 24000, 6),
                       SensorModel(resonance=3500.0, damping_ratio=0.05, noise=0.3, full_scale=2000.0, seed=3)),
}


def _simulated_campaign(case: str):
    """Classified labels of a case's simulated campaign, and per cut the once-per-tooth verdicts
    (growing, not converged)."""
    make, speeds, sensor = CASES[case]
    system, operation = make()
    si = spec.system_to_si(system, operation)
    omega = speeds * 2 * np.pi / 60
    limit = compute_lobes(si, omega, 0.05, "sdm", SDM).depth_limit
    assert np.all(np.isfinite(limit))
    entries, recordings, verdicts = [], {}, {}
    for w, rpm, a in zip(omega, speeds, limit):
        for f in DEPTH_FACTORS:
            r = simulate_cut(si, float(w), float(f * a), revolutions=REVOLUTIONS, sample_rate=SAMPLE_RATE,
                             surface="angular", sensor=sensor)
            cid = f"n{rpm:.0f}_a{f:g}"
            # the simulator's own reading of its once-per-period samples (simulate/core.py)
            first = int(math.ceil(r.ramp_time / r.period - 1e-9))
            g = growth_indicator(r.once_per_period[first:, :2], CONVERGED_FRACTION * si.cut.feed_per_tooth)
            growing = bool(g.growth > GROWTH_THRESHOLD and g.late_rms > g.floor)
            # a chatter limit cycle saturated by the tool leaving the cut can wander and read a
            # growth below the threshold, yet its deviations stay of the order of the feed
            unconverged = growing or g.late_rms > UNCONVERGED_FRACTION * si.cut.feed_per_tooth
            verdicts[cid] = (growing, unconverged)
            recordings[cid] = recording_from_simulation(r, idle_revolutions=5, offset_n=4.0, drift_n_per_s=15.0,
                                                        seed=len(entries))
            entries.append(CutEntry(id=cid, spindle_speed_rpm=float(rpm), axial_depth_mm=float(f * a * 1e3),
                                    signals=SignalsEntry(file=f"cuts/{cid}.csv", sample_rate_hz=SAMPLE_RATE)))
    camp = Campaign(title=case, model=NominalModel(system=system, operation=operation), cuts=entries)
    labels = {c.id: c.label for c in solve_identification(CampaignData(campaign=camp, recordings=recordings)).cuts}
    assert set(labels) == set(verdicts)
    return labels, verdicts


@pytest.fixture(scope="module")
def simulated() -> dict[str, tuple]:
    """Every case simulated and classified once for the tests of this module."""
    return {case: _simulated_campaign(case) for case in CASES}


@pytest.mark.parametrize("case", list(CASES))
def test_ratio_criterion_agrees_with_once_per_tooth_convergence(simulated, case):
    labels, verdicts = simulated[case]
    disagree = [(cid, labels[cid], verdicts[cid]) for cid in labels if (labels[cid] == "chatter") != verdicts[cid][1]]
    rate = 1 - len(disagree) / len(labels)
    # the acceptance criterion: at least 95 % agreement away from the boundary, for every system
    assert rate >= 0.95, f"{case}: agreement {rate:.3f}; (cut, ratio label, (growing, unconverged)) {disagree}"
    # the set spans the boundary: both verdicts occur, so agreement is not trivially won
    assert 0 < sum(v[1] for v in verdicts.values()) < len(verdicts)


def test_ratio_criterion_agrees_with_the_simulators_growth_verdict(simulated):
    # the same cuts against the simulator's growth verdict alone (no convergence level): pooled
    # over the three systems (108 cuts), at least 95 % agree; the misses are saturated limit cycles
    agree = total = 0
    for labels, verdicts in simulated.values():
        agree += sum((labels[c] == "chatter") == verdicts[c][0] for c in labels)
        total += len(labels)
    assert agree / total >= 0.95, f"{agree}/{total}"


# --------------------------------------------------------------------------- sign convention
K = np.array([796e6, 168e6, 60e6, 20e3, 15e3, 4e3])


def _rigid(flutes: int, radial_ratio: float, down: bool, diameter: float = 0.008) -> MillingSystem:
    return MillingSystem(
        tool=Tool(diameter=diameter, flutes=flutes, helix=0.0, pitch=np.full(flutes, 2 * np.pi / flutes)),
        law=CutLaw(*K), machine=ModalSet.concatenate(), workpiece=None,
        cut=Cut(radial_depth=radial_ratio * diameter, feed_per_tooth=1e-4, down_milling=down),
    )


@pytest.mark.parametrize("flutes, radial_ratio, down", [(1, 1.0, True), (3, 0.4, True), (2, 0.3, False)])
def test_simulated_rigid_forces_on_the_workpiece_match_closed_form(flutes, radial_ratio, down):
    system = _rigid(flutes, radial_ratio, down)
    w, a = 12000 * 2 * np.pi / 60, 1.5e-3
    r = simulate_cut(system, w, a, revolutions=40, sample_rate=48000.0, surface="angular", ramp_revolutions=0)
    entry, exit_ = system.cut.immersion_angles(system.tool.diameter)
    mean = mean_force_design(flutes, a, 1e-4, entry, exit_) @ K
    # 1 %: the simulator resolves the immersion window to a fraction of its 1-degree bins
    np.testing.assert_allclose(r.mean_force, mean, rtol=0.01, atol=0.01 * np.abs(mean).max())
    # the instantaneous forces agree too, sign and phase: a wrong sign would give ~200 %; the
    # residual (< 5 % of the peak) is the simulator's anti-aliasing filter at the force jumps
    # that the edge forces make at entry and exit
    F = rigid_cut_forces(r.time, w / (2 * np.pi), flutes, a, 1e-4, entry, exit_, K)
    err = np.sqrt(np.mean((F.T - r.force_true) ** 2, axis=0)) / np.abs(F).max(axis=1)
    assert np.all(err < 0.05), err


def test_synthetic_campaign_and_simulation_record_the_same_mean_forces():
    rpm, depth_mm, feed_mm = 12000.0, 1.5, 0.1
    system = _rigid(1, 1.0, True)
    r = simulate_cut(system, rpm * 2 * np.pi / 60, depth_mm * 1e-3, revolutions=40, sample_rate=48000.0,
                     surface="angular", ramp_revolutions=0)
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    truth = SyntheticTruth(modes=modes, coefficients=K, cuts=(SyntheticCut("c", rpm, depth_mm, feed_mm),),
                           frf_pairs=(("x", "x"),), force_noise_n=0.0, drift_n_per_s=0.0, offset_n=0.0,
                           sample_rate_hz=48000.0, revolutions=40)
    rec = make_campaign(truth).recordings["c"]
    xs = [rec.channels[n] for n in ("Fx_N", "Fy_N", "Fz_N")]
    win = steady_window(xs, rec.sample_rate, rpm / 60)
    synthetic_mean = np.array([remove_baseline(x, win)[win.start: win.stop].mean() for x in xs])
    # same cut, same law, two independent force models: 1 % as above
    np.testing.assert_allclose(synthetic_mean, r.mean_force, rtol=0.01, atol=0.01 * np.abs(r.mean_force).max())
