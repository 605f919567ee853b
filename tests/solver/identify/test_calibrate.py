"""calibrate_campaign on synthetic campaigns of known truth (modes, coefficients, noise, labels),
and on campaigns that lack a part."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from solver import spec
from solver.identify.calibrate import Calibration, calibrate_campaign
from solver.identify.windows import steady_window
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.io.campaign import CampaignData
from solver.model import ModalSet

MODES = ModalSet(2 * np.pi * np.array([2834.0, 3400.0]), np.array([0.03, 0.025]), np.array([1e7, 2e7]),
                 np.eye(3)[:2])
K = np.array([796e6, 168e6, 0.0, 0.0, 0.0, 0.0])
NOISE_N = 0.5


def _cuts():
    cuts = [SyntheticCut(f"f{i}", 9000, 0.5, f) for i, f in enumerate((0.05, 0.1, 0.15))]
    cuts += [SyntheticCut(f"s{i}", s, d, 0.1) for i, (s, d) in enumerate(
        [(9000, 1.0), (9000, 1.5), (12000, 0.5), (12000, 1.0), (12000, 1.5), (15000, 0.5), (15000, 1.0),
         (15000, 2.0), (9000, 2.0), (12000, 2.0)])]
    cuts += [SyntheticCut("c0", 15000, 3.0, 0.1, label="chatter", chatter_frequency_hz=2790.0, chatter_amplitude_n=60.0),
             SyntheticCut("c1", 9000, 3.0, 0.1, label="chatter", chatter_frequency_hz=2810.0, chatter_amplitude_n=60.0)]
    return tuple(cuts)


@pytest.fixture(scope="module")
def data():
    truth = SyntheticTruth(modes=MODES, coefficients=K, cuts=_cuts(), flutes=2, diameter_mm=10.0,
                           force_noise_n=NOISE_N, offset_n=3.0, drift_n_per_s=10.0, revolutions=30,
                           frf_noise=0.01, sample_rate_hz=25_000.0)
    return make_campaign(truth)


@pytest.fixture(scope="module")
def cal(data):
    return calibrate_campaign(data)


def test_labels_recomputed_and_features_given(cal, data):
    assert isinstance(cal, Calibration) and set(cal.cuts) == {c.id for c in data.campaign.cuts}
    for cut in data.campaign.cuts:
        cc = cal.cuts[cut.id]
        assert cc.label == cut.label, cut.id
        assert cc.features.revolutions >= 20 and set(cc.features.mean_force) == {"Fx_N", "Fy_N", "Fz_N"}
    assert cal.cuts["c0"].chatter_frequency == pytest.approx(2790.0, abs=15.0)
    assert np.isnan(cal.cuts["s0"].chatter_frequency)
    assert cal.label_rule == "non-tooth" and cal.sync_reference is None


def test_modes_refitted_with_uncertainty_in_the_nominal_structure(cal):
    assert cal.mode_source == ("frf", "frf") and cal.modes.count == 2
    np.testing.assert_allclose(cal.modes.omega_n, MODES.omega_n, rtol=2e-3)
    np.testing.assert_allclose(cal.modes.stiffness, MODES.stiffness, rtol=0.05)
    np.testing.assert_allclose(cal.modes.direction, MODES.direction)
    # the standard deviations are small and positive, and the truth within 4 of them
    sd = cal.mode_std
    assert np.all(sd > 0) and np.all(sd[:, 0] / cal.modes.omega_n < 2e-3)
    assert np.all(np.abs(cal.modes.omega_n - MODES.omega_n) < 4 * sd[:, 0])


def test_coefficients_with_edge_decision_and_covariance(cal):
    c = cal.coefficients
    assert not c.edge_test.identified and c.values[3] == 0.0
    for k in (0, 1):
        assert c.intervals[k, 0] <= K[k] <= c.intervals[k, 1]
        assert np.sqrt(c.covariance[k, k]) < 0.05 * K[k]
    assert set(c.cut_ids) == {f"f{i}" for i in range(3)} | {f"s{i}" for i in range(10)}
    assert cal.reference_temperature == 25.0
    assert any("edge terms held at zero" in n for n in cal.notes)
    # the calibrated system carries them (and the refitted modes) for a simulation or lobe request
    assert cal.system.cutting.kt_n_per_mm2 == pytest.approx(c.values[0] * 1e-6)
    assert cal.system.machine.modes[0].frequency_hz == pytest.approx(cal.modes.omega_n[0] / 2 / np.pi)


def test_noise_per_channel_estimated_from_the_recordings(cal):
    # the synthetic chain adds white noise of NOISE_N on every channel (the criterion reads Fx, Fy)
    assert set(cal.noise) == {"Fx_N", "Fy_N"}
    for ch in ("Fx_N", "Fy_N"):
        assert cal.noise[ch] == pytest.approx(NOISE_N, rel=0.1)


def test_simulated_signals_go_through_the_same_criterion(cal, data):
    rec = data.recordings["c0"]
    f = cal.features_of(rec.channels, rec.sample_rate, 15000 / 60.0, 2)
    assert f.label == "chatter" and f.ratio == pytest.approx(cal.cuts["c0"].ratio, rel=1e-12)


def test_campaign_without_frfs_keeps_the_nominal_modes(data):
    camp = data.campaign.model_copy(update={"frfs": []})
    cal = calibrate_campaign(CampaignData(campaign=camp, frfs={}, recordings=data.recordings))
    assert cal.mode_source == ("nominal", "nominal") and np.all(np.isnan(cal.mode_std))
    assert any("no tool-point FRF" in n for n in cal.notes)
    assert cal.coefficients is not None


def test_campaign_without_signals_is_calibrated_from_what_it_has(data):
    cuts = [c.model_copy(update={"signals": None}) for c in data.campaign.cuts]
    camp = data.campaign.model_copy(update={"cuts": cuts})
    cal = calibrate_campaign(CampaignData(campaign=camp, frfs=data.frfs, recordings={}))
    assert cal.cuts == {} and cal.coefficients is None and cal.noise == {}
    assert cal.modes.count == 2 and any("no cut has signals" in n for n in cal.notes)
    assert isinstance(cal.system, spec.System)


def test_runout_campaign_labels_by_asynchronous_content():
    # 2 flutes with 15 um runout seen at the spindle frequency on every cut, calibration cuts too
    truth = SyntheticTruth(modes=MODES, coefficients=K, cuts=_cuts(), flutes=2, diameter_mm=10.0,
                           force_noise_n=0.5, revolutions=30, sample_rate_hz=25_000.0)
    data = make_campaign(truth)
    recs = {}
    for cut in data.campaign.cuts:
        rec = data.recordings[cut.id]
        n = rec.samples
        t = np.arange(n) / rec.sample_rate
        f = cut.spindle_speed_rpm / 60.0
        win = steady_window([rec.channels["Fx_N"], rec.channels["Fy_N"]], rec.sample_rate, f)
        on = (np.arange(n) >= win.engaged_start) & (np.arange(n) < win.engaged_stop)
        amp = 0.25 * np.ptp(rec.channels["Fy_N"][win.start: win.stop])
        ch = dict(rec.channels)
        ch["Fy_N"] = ch["Fy_N"] + amp * np.sin(2 * np.pi * f * t) * on
        recs[cut.id] = dataclasses.replace(rec, channels=ch)
    cal = calibrate_campaign(CampaignData(campaign=data.campaign, frfs=data.frfs, recordings=recs))
    assert cal.label_rule == "asynchronous" and cal.sync_reference > 0.1
    for cut in data.campaign.cuts:
        assert cal.cuts[cut.id].label == cut.label, cut.id


def test_campaign_without_a_model_gives_its_fitted_modes_only(data):
    camp = data.campaign.model_copy(update={"model": None})
    cal = calibrate_campaign(CampaignData(campaign=camp, frfs=data.frfs, recordings=data.recordings))
    assert cal.system is None and cal.cuts == {} and cal.coefficients is None
    assert cal.mode_source == ("frf", "frf")
    np.testing.assert_allclose(np.sort(cal.modes.omega_n), MODES.omega_n, rtol=2e-3)
    assert any("number of flutes" in n for n in cal.notes) and any("no nominal model" in n for n in cal.notes)
