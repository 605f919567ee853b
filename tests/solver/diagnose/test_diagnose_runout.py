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
