"""Runout concealed from the nominal model of a three-flute cutter, on cuts simulated in the time
domain (the simulator's own runout: flute radii R + rho cos(theta_j - lambda) cutting the
surface the earlier flutes left).

The diagnosis steers its runout search with a rigid chip model (:mod:`solver.diagnose.spectrum`,
h_j = f_z sin(phi) + r_j - r_{j-1}) and judges it by simulating every cut again; 15 % is the
parameter target of the diagnosis benchmark.
"""

from __future__ import annotations

import copy

import pytest

from solver.diagnose import diagnose
from solver.diagnose.likelihood import ModelState
from solver.diagnose.synthetic import PlannedCut, nominal_model, simulated_campaign

from _diagnose_kit import seed_model

RUNOUT_UM = 10.0


@pytest.fixture(scope="module")
def report():
    m = seed_model()
    system = copy.deepcopy(m["system"])
    system["tool"]["flutes"] = 3
    truth = copy.deepcopy(system)
    truth["tool"].update(runout_um=RUNOUT_UM, runout_angle_deg=30.0)
    plan = [(s, a, fz) for s in (16200.0, 17800.0, 19400.0) for a in (0.2, 0.3) for fz in (0.05, 0.1)]
    cuts = [PlannedCut(f"r{i:02d}", s, a, "block", 25.0, fz) for i, (s, a, fz) in enumerate(plan)]
    data = simulated_campaign(nominal_model(system, m["operation"]), ModelState(truth), cuts, {"block": {}},
                              revolutions=40)
    return diagnose(data)


def test_runout_is_located_in_the_spectra(report):
    # the calibrated simulation (no runout) misses the once-per-revolution harmonics of the recordings
    spectra = [w for w in report.where if w.kind == "spectrum" and w.significant]
    assert spectra and sum(len(w.cuts) for w in spectra) >= 6
    assert all(c.label == "stable" for c in report.cuts)


def test_runout_is_selected_and_recovered(report):
    assert report.selected == ["runout"]
    (h,) = [h for h in report.hypotheses if h.selected]
    assert h.parameters["runout_um"] == pytest.approx(RUNOUT_UM, rel=0.15)
    assert h.delta_bic < -6 and h.cross_validated_gain > 0
    assert report.fit.after.negative_log_likelihood < report.fit.before.negative_log_likelihood
    assert report.model.system.tool.runout_um == pytest.approx(h.parameters["runout_um"])


@pytest.mark.parametrize("flutes, runout_um", [(2, 3.27), (3, 7.3), (2, 16.0)])
def test_the_runout_fit_resolves_the_radius_between_its_grid_points(flutes, runout_um):
    # recorded harmonics that are exactly those of the rigid chip model but one's: the fit must
    # return its radius, not the 2 um grid's nearest point or the first point of the refining
    # search, nor one pulled by the odd cut
    import types

    import numpy as np

    from solver import spec
    from solver.diagnose import hypotheses as H
    from solver.diagnose.features import CutFeatures
    from solver.diagnose.spectrum import runout_harmonics

    K = np.array([800e6, 300e6, 0.0, 0.0])
    diameter = 10.0
    angles = np.arange(flutes) * 2 * np.pi / flutes
    cases = []
    plan = [(0.5e-3, 0.05), (1e-3, 0.1), (0.5e-3, 0.1), (0.5e-3, 0.1), (1e-3, 0.05), (1e-3, 0.1)]
    for j, (depth, fz) in enumerate(plan):
        op = spec.Operation(radial_depth_mm=4.0, feed_per_tooth_mm=fz, milling="down", workpiece_temperature_degc=25.0)
        entry, exit_ = spec.operation_to_si(op).immersion_angles(diameter * 1e-3)
        h = runout_harmonics(angles, runout_um * 1e-6, 0.0, depth, fz * 1e-3, entry, exit_,
                             np.array([K[0], K[1], 0.0, 0.0, 0.0]), 2 * flutes)
        if j == len(plan) - 1:
            h = h * 0.5  # a cut near its limit: half its once-per-revolution force taken by vibration
        f = CutFeatures(ratio=0.01, chatter=False, chatter_freq=float("nan"), peak_freq=float("nan"),
                        mean_force=np.zeros(2), harmonics=h, noise=np.full(2, 0.01), revolutions=20)
        cases.append(types.SimpleNamespace(features=f, operation=op, depth=depth, temperature=25.0))
    ctx = types.SimpleNamespace(
        cases=cases, flutes=flutes, K=K, sims0={i: object() for i in range(len(cases))},
        base=types.SimpleNamespace(system={"tool": {"diameter_mm": diameter, "flutes": flutes}},
                                   copy=lambda: types.SimpleNamespace(system={"tool": {}})),
        evaluate=lambda state, idx: np.zeros(len(cases)))
    outcome, *_ = H.runout(ctx, [])
    assert outcome.parameters["runout_um"] == pytest.approx(runout_um, abs=0.1)


def test_a_flute_that_misses_leaves_its_chip_to_the_next():
    # runout beyond the feed: the short flute of two never cuts, and the long one removes what it
    # left itself a revolution before, two feeds deep; the forces are those of one flute at 2 f_z
    import numpy as np

    from solver.diagnose.spectrum import runout_harmonics

    K = np.array([800e6, 300e6, 0.0, 20e3, 10e3])
    depth, fz, entry, exit_ = 1e-3, 50e-6, 0.0, np.pi / 2
    two = runout_harmonics(np.array([0.0, np.pi]), 40e-6, 0.0, depth, fz, entry, exit_, K, 6)
    one = runout_harmonics(np.array([0.0]), 0.0, 0.0, depth, 2 * fz, entry, exit_, K, 6)
    np.testing.assert_allclose(two, one, rtol=1e-9, atol=1e-9 * one.max())
    # small runout: every flute cuts, the previous flute's surface is the one cut
    small = runout_harmonics(np.array([0.0, np.pi]), 5e-6, 0.0, depth, fz, entry, exit_, K, 6)
    assert small[:, 0].max() > 0.05 * small[:, 1].max()  # the once-per-revolution order appears
