"""The zero of the force channels from the gaps between tooth passes: recovered offset and drift
against the ones added to a rigid cut's forces (computed with finer axial slices than the waveform
the estimate matches), no estimate where the teeth leave no gap, and intervals of the cutting
coefficients that hold when the cuts of one speed share an error."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.identify import coefficients as co
from solver.identify.baseline import estimate_baseline, gap_fraction
from solver.identify.coefficients import MeanForceSample, fit_cutting_coefficients_tested, mean_force_design, \
    rigid_cut_forces

K = np.array([800e6, 240e6, 0.0, 0.0, 0.0, 0.0])
FS = 50_000.0


def _helical_forces(t, spindle_freq, flutes, depth, feed, entry, exit_, lag, slices=64):
    out = np.zeros((3, t.size))
    for z in (np.arange(slices) + 0.5) / slices:
        out += rigid_cut_forces(t - z * lag / (2 * math.pi * spindle_freq), spindle_freq, flutes, depth / slices,
                                feed, entry, exit_, K)
    return out[:2].T


def _record(rng, rpm=9000.0, flutes=3, diameter=10e-3, ae=3e-3, depth=2e-3, helix_deg=30.0, feed=0.1e-3,
            offset=(3.0, -5.0), slope=(10.0, -4.0), noise=1.0, seconds=0.2):
    entry, exit_ = math.acos(2 * ae / diameter - 1), math.pi
    lag = 2 * depth * math.tan(math.radians(helix_deg)) / diameter
    t = np.arange(int(seconds * FS)) / FS
    t0 = rng.uniform(0, 60.0 / rpm)  # the record starts at an unknown tool angle
    clean = _helical_forces(t + t0, rpm / 60.0, flutes, depth, feed, entry, exit_, lag)
    tc = t - 0.5 * (t[0] + t[-1])
    base = np.asarray(offset)[None, :] + np.asarray(slope)[None, :] * tc[:, None]
    x = clean + base + noise * rng.standard_normal(clean.shape)
    geometry = dict(sample_rate=FS, spindle_freq=rpm / 60.0, flutes=flutes, axial_depth=depth, feed=feed,
                    entry=entry, exit_=exit_, helix_lag=lag)
    return x, clean, geometry


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_offset_and_drift_are_recovered_from_the_gaps(seed):
    rng = np.random.default_rng(seed)
    x, clean, g = _record(rng)
    # the estimate's shape uses other coefficients than the truth: only the gap matters
    b = estimate_baseline(x, coefficients=K * np.array([1.1, 0.8, 0, 0, 0, 0]), **g)
    assert b is not None and b.samples > 1000
    # about 2000 gap samples with 1 N noise: 0.02 N on the offset, 0.4 N/s on the slope
    assert b.offset["Fx_N"] == pytest.approx(3.0, abs=0.1) and b.offset["Fy_N"] == pytest.approx(-5.0, abs=0.1)
    assert b.slope["Fx_N"] == pytest.approx(10.0, abs=2.0) and b.slope["Fy_N"] == pytest.approx(-4.0, abs=2.0)
    corrected_mean = x.mean(axis=0) - np.array([b.offset["Fx_N"], b.offset["Fy_N"]])
    np.testing.assert_allclose(corrected_mean, clean.mean(axis=0), atol=0.1)


@pytest.mark.parametrize("rpm, flutes", [(24000.0, 3), (12000.0, 2), (15000.0, 4)])
def test_a_tooth_period_of_few_sample_phases_still_gives_the_baseline(rpm, flutes):
    # at 50 kHz a tooth period of 41 2/3, 125 or 50 samples: the samples fall on 125, 125 or 50
    # phases of it only, fewer than the average's 256 bins
    rng = np.random.default_rng(7)
    x, clean, g = _record(rng, rpm=rpm, flutes=flutes, ae=2.5e-3, depth=1e-3)
    b = estimate_baseline(x, coefficients=K, **g)
    assert b is not None
    corrected_mean = x.mean(axis=0) - np.array([b.offset["Fx_N"], b.offset["Fy_N"]])
    np.testing.assert_allclose(corrected_mean, clean.mean(axis=0), atol=0.1)


def test_the_rigid_mean_force_follows_from_the_corrected_record():
    # a whole number of revolutions: the mean of the clean helical forces is the closed form
    rng = np.random.default_rng(5)
    x, clean, g = _record(rng, rpm=9000.0, seconds=0.2)  # 30 revolutions
    b = estimate_baseline(x, coefficients=K, **g)
    mean = x.mean(axis=0) - np.array([b.offset["Fx_N"], b.offset["Fy_N"]])
    closed = mean_force_design(3, 2e-3, 0.1e-3, g["entry"], g["exit_"])[:2] @ K
    np.testing.assert_allclose(mean, closed, rtol=0.01, atol=0.1)


def test_no_baseline_where_the_teeth_leave_no_gap():
    rng = np.random.default_rng(0)
    # a slot: some tooth always cuts
    x, _, g = _record(rng, ae=10e-3)
    assert gap_fraction(g["flutes"], g["entry"], g["exit_"], g["helix_lag"]) < 0
    assert estimate_baseline(x, coefficients=K, **g) is None
    # half immersion with four flutes and a long helix: the passes overlap
    x, _, g = _record(rng, flutes=4, ae=5e-3, depth=3e-3)
    assert estimate_baseline(x, coefficients=K, **g) is None


def test_no_baseline_from_a_record_unlike_the_cut():
    # noise alone (or a cut of another geometry) does not match the waveform: no estimate
    rng = np.random.default_rng(3)
    _, _, g = _record(rng)
    assert estimate_baseline(20.0 * rng.standard_normal((10_000, 2)), coefficients=K, **g) is None


def _speed_samples(rng, speed_bias: float, noise: float, with_speeds: bool):
    out = []
    for rpm in (900.0, 1500.0, 9000.0, 12000.0, 15000.0):
        bias = 1.0 + speed_bias * rng.standard_normal()  # the law departs alike at one speed
        for feed in (0.05e-3, 0.1e-3, 0.15e-3):
            for depth in (0.5e-3, 1e-3, 1.5e-3):
                entry = math.acos(2 * 0.3 - 1)
                f = mean_force_design(3, depth, feed, entry, math.pi) @ K * bias
                out.append(MeanForceSample(f"c{len(out)}", 3, depth, feed, entry, math.pi, 25.0,
                                           f + noise * rng.standard_normal(3),
                                           spindle_speed=rpm if with_speeds else float("nan")))
    return out


def test_intervals_clustered_by_speed_hold_an_error_shared_by_the_cuts_of_a_speed(monkeypatch):
    # 3 % departure of the law per speed, 0.05 N noise: the i.i.d. intervals (speeds unknown)
    # hold the truth on about 63 % of 80 trials; clustered by speed on about 88 % (the sandwich
    # of five clusters falls a little short of its 95 %)
    monkeypatch.setattr(co, "LAW_RELATIVE_ERROR", 0.0)
    rng = np.random.default_rng(11)

    def coverage(with_speeds: bool) -> float:
        hits = []
        for _ in range(40):
            fit = fit_cutting_coefficients_tested(_speed_samples(rng, 0.03, 0.05, with_speeds), edges=False)
            hits += list((fit.intervals[:2, 0] <= K[:2]) & (K[:2] <= fit.intervals[:2, 1]))
        return float(np.mean(hits))

    assert coverage(False) < 0.75
    assert coverage(True) > 0.8


def test_the_law_error_widens_every_interval_by_its_share():
    rng = np.random.default_rng(2)
    fit = fit_cutting_coefficients_tested(_speed_samples(rng, 0.0, 0.0, True), edges=False)
    half = 0.5 * (fit.intervals[:2, 1] - fit.intervals[:2, 0])
    # noise-free: the half-width is the law's 1 % at 95 %
    np.testing.assert_allclose(half, 1.959964 * co.LAW_RELATIVE_ERROR * K[:2], rtol=1e-6)


def test_no_baseline_where_a_sensor_resonance_rings_into_the_gap():
    # a lightly damped dynamometer resonance near the tooth harmonics rings after each pass:
    # the gap is no zero, and its mean would bias the offset by newtons
    from solver.simulate.sensor import SensorModel, apply_sensor

    rng = np.random.default_rng(4)
    x, clean, g = _record(rng, rpm=18000.0, noise=0.2)
    assert estimate_baseline(x, coefficients=K, **g) is not None
    rung = apply_sensor(clean, FS, SensorModel(resonance=2700.0, damping_ratio=0.03)) + (x - clean)
    assert estimate_baseline(rung, coefficients=K, **g) is None


def test_the_idle_segments_read_zero_after_the_baselines_are_removed():
    # the synthetic campaign frames each cut by idle revolutions (no force: offset and drift only);
    # the baseline is estimated from the gaps of the one-flute slot and must zero them too, while
    # the campaign handed in keeps its raw recordings
    from solver.identify.baseline import remove_baselines
    from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
    from solver.model import ModalSet

    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = tuple(SyntheticCut(f"s{i}", 16200, 1.0, 0.1) for i in range(3))
    truth = SyntheticTruth(modes=modes, coefficients=K, cuts=cuts, frf_pairs=(("x", "x"),), revolutions=40,
                           offset_n=10.0, drift_n_per_s=40.0, force_noise_n=0.5)
    data = make_campaign(truth)
    raw = {cid: rec.channels["Fx_N"].copy() for cid, rec in data.recordings.items()}
    notes: list[str] = []
    out = remove_baselines(data, notes)
    assert notes[0].startswith("force baselines: offset and drift of Fx, Fy removed on 3 of 3 recorded cuts")
    idle = int(round(truth.idle_revolutions * truth.sample_rate_hz / (16200 / 60.0)))
    raw_idle = []
    for cid, rec in out.recordings.items():
        np.testing.assert_array_equal(data.recordings[cid].channels["Fx_N"], raw[cid])
        for ch in ("Fx_N", "Fy_N"):
            x = rec.channels[ch]
            assert abs(x[:idle].mean()) < 0.2 and abs(x[-idle:].mean()) < 0.2
            raw_idle.append(abs(data.recordings[cid].channels[ch][:idle].mean()))
    assert max(raw_idle) > 2.0  # offsets of up to 10 N were there to remove


def test_an_uneven_pitch_keeps_the_recordings_as_they_are():
    from dataclasses import replace

    from solver.identify.baseline import remove_baselines
    from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
    from solver.model import ModalSet

    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    truth = SyntheticTruth(modes=modes, coefficients=K, cuts=(SyntheticCut("s0", 16200, 1.0, 0.1),),
                           frf_pairs=(("x", "x"),), revolutions=20, flutes=2)
    data = make_campaign(truth)
    doc = data.campaign.model_dump(mode="json")
    doc["model"]["system"]["tool"]["pitch_angles_deg"] = [170.0, 190.0]
    data = replace(data, campaign=type(data.campaign).model_validate(doc))
    notes: list[str] = []
    out = remove_baselines(data, notes)
    assert notes == ["force baselines: not estimated (an uneven pitch: the gaps between tooth passes differ)"]
    assert out is data
