"""Runout concealed from the nominal model of a three-flute cutter, on cuts simulated in the time
domain (the simulator's own runout: flute radii R + rho cos(theta_j - lambda) cutting the
surface the earlier flutes left).

The diagnosis fits runout with its own rigid chip model (:mod:`solver.diagnose.spectrum`,
h_j = f_z sin(phi) + r_j - r_{j-1}), an independent route to the same physics; with 10 um of
runout against feeds of 50-100 um every flute keeps cutting, where the two agree to the
simulator's discretisation of the surface, hence 5 %.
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
    (w,) = [w for w in report.where if w.significant]
    assert w.kind == "spectrum" and "spindle harmonics" in w.what and len(w.cuts) == 12
    # the naive criterion (tooth harmonics only forced) calls these cuts chatter; they are stable
    assert "took them for chatter" in w.what
    assert all(c.label == "stable" for c in report.cuts)


def test_runout_is_selected_and_recovered(report):
    assert report.selected == ["runout"]
    (h,) = [h for h in report.hypotheses if h.selected]
    assert h.parameters["runout_um"] == pytest.approx(RUNOUT_UM, rel=0.05)
    assert h.delta_bic < -100 and h.cross_validated_gain > 0
    assert report.fit.after.harmonic_nrmse < 0.1 * report.fit.before.harmonic_nrmse
    assert report.model.system.tool.runout_um == pytest.approx(h.parameters["runout_um"])
