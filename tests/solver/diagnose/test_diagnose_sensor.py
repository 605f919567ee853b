"""A dynamometer resonance concealed from the diagnosis: stable cuts simulated in the time domain
and recorded through the simulator's sensor model (a unit-gain second-order resonance,
discretised with a zero-order hold at the sample rate). The diagnosis fits a continuous
resonance to the tooth-harmonic amplitudes against the rigid force law, an independent route
(transfer and discretisation differ by well under 1 % in magnitude at 2.5 kHz of 20 kHz); with
12 cuts at six speeds the harmonics sample the resonance densely: 3 % on the frequency, and 8 %
on the damping ratio (the width, set by a few harmonics inside it; 0.044 lies between two points
of the fit's starting grid, 11 % from the nearer, so the polish must carry it there; measured
1.1 %).
"""

from __future__ import annotations

import copy

import pytest

from solver.diagnose import diagnose
from solver.diagnose.likelihood import ModelState
from solver.diagnose.synthetic import PlannedCut, nominal_model, simulated_campaign
from solver.simulate import SensorModel

from _diagnose_kit import seed_model

F_SENSOR, Z_SENSOR = 2500.0, 0.044


def _campaign(sensor):
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    plan = [(s, a) for s in (15800.0, 16600.0, 17400.0, 18200.0, 19000.0, 19800.0) for a in (0.5, 1.0)]
    cuts = [PlannedCut(f"s{i:02d}", s, a) for i, (s, a) in enumerate(plan)]
    return simulated_campaign(nominal, ModelState(copy.deepcopy(m["system"])), cuts, {"block": {}},
                              revolutions=40, sensor=sensor)


@pytest.fixture(scope="module")
def report():
    return diagnose(_campaign(SensorModel(resonance=F_SENSOR, damping_ratio=Z_SENSOR)))


def test_sensor_resonance_is_located(report):
    spectra = [w for w in report.where if w.kind == "spectrum" and w.significant]
    assert spectra


def test_sensor_resonance_is_selected_and_recovered(report):
    assert report.selected == ["sensor_dynamics"]
    (h,) = [h for h in report.hypotheses if h.selected]
    assert h.parameters["frequency_hz"] == pytest.approx(F_SENSOR, rel=0.03)
    assert h.parameters["damping_ratio"] == pytest.approx(Z_SENSOR, rel=0.08)
    assert h.delta_bic < -6 and h.cross_validated_gain > 0
    # the sensor shapes the recording, not the cut: the labels stay those of the calibrated model
    assert all(c.predicted_after == c.predicted_before for c in report.cuts)


def test_ideal_sensor_selects_none():
    report = diagnose(_campaign(None))
    assert report.selected == ["none"]
    assert not report.mismatch_found
