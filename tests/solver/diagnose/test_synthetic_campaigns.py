"""Concealed-effect campaigns recorded from the time-domain simulator: the plan is of the kind a
shop records, the dynamometer chain does what it says, the campaign reads back, and each effect
changes what it physically can and nothing else (same seed, effect on vs off)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.diagnose.synthetic import (
    BAR,
    BLOCK,
    EFFECTS,
    benchmark_set,
    draw_campaign,
    ratio_label,
    simulate_shop_campaign,
    write_generated,
)
from solver.errors import InvalidInputError
from solver.identify.chatter import amplitude_spectrum
from solver.io import read_campaign
from solver.simulate import DynamometerChain, record_chain

SEED = 5
FS = 50_000.0


def test_a_cut_whose_response_diverges_leaves_the_campaign():
    """A soft bar mode (0.39 MN/m) that a 2 mm cut at 1210 rpm drives past a tool radius: the
    simulation stops there, no record is left to keep, and the cut is dropped, said in the truth."""
    d = draw_campaign("workpiece_mode", 9001, 1)
    assert d.parameters["stiffness_n_per_m"] < 4e5
    gen = simulate_shop_campaign(d, cut_ids=["c034", "c035"])
    assert [c.id for c in gen.data.campaign.cuts] == ["c034"] == [t["id"] for t in gen.truth["cuts"]]
    assert [x["id"] for x in gen.truth["dropped_cuts"]] == ["c035"]
    assert gen.data.recordings["c034"].channels["Fx_N"].size == 10000


# ---- the dynamometer chain --------------------------------------------------------------------

def test_chain_quantises_to_the_converter_step_and_clips_at_the_range():
    chain = DynamometerChain(full_scale=100.0, lowpass=None, noise=0.0, offset=0.0, drift=0.0)
    x = np.linspace(-150.0, 150.0, 20001)
    y = record_chain(x, FS, chain)[:, 0]
    lsb = 200.0 / 2**16
    assert chain.lsb == pytest.approx(lsb)
    np.testing.assert_allclose(y / lsb, np.round(y / lsb), atol=1e-9)
    inside = np.abs(x) < 99.0
    assert np.abs(y[inside] - x[inside]).max() <= 0.5 * lsb + 1e-12
    assert y.max() <= 100.0 - lsb + 1e-12 and y.min() >= -100.0


def test_chain_offset_and_drift_are_a_straight_line_within_their_bounds():
    t = np.arange(10000)
    drifts = []
    for seed in range(5):
        chain = DynamometerChain(full_scale=1000.0, lowpass=None, noise=0.0, offset=0.002, drift=0.002, seed=seed)
        y = record_chain(np.zeros((10000, 2)), FS, chain)
        for col in y.T:
            fit = np.polyfit(t, col, 1)
            assert np.abs(col - np.polyval(fit, t)).max() <= chain.lsb  # linear up to quantisation
            assert abs(col[0]) <= 2.0 + chain.lsb  # offset <= 0.2 % of 1000 N
            assert abs(col[-1] - col[0]) <= 2.0 + 2 * chain.lsb  # drift over the record <= 0.2 %
            drifts.append(abs(col[-1] - col[0]))
    assert max(drifts) > 1.0  # and the channels do drift, by up to the bound


@pytest.mark.parametrize("f_hz", [2_000.0, 18_000.0, 23_000.0])
def test_chain_low_pass_is_zero_phase_with_the_butterworth_gain(f_hz):
    chain = DynamometerChain(full_scale=1e4, lowpass=20_000.0, noise=0.0, offset=0.0, drift=0.0, bits=32)
    n = 20000
    t = np.arange(n) / FS
    x = np.sin(2 * np.pi * f_hz * t)
    y = record_chain(x, FS, chain)[:, 0]
    mid = slice(n // 4, 3 * n // 4)  # away from the edge transients of the forward-backward pass
    # digital Butterworth of order N: |H|^2 = 1 / (1 + (tan(w/2) / tan(wc/2))^(2N)); filtfilt squares it
    w, wc = 2 * np.pi * f_hz / FS, 2 * np.pi * 20_000.0 / FS
    gain = 1.0 / (1.0 + (np.tan(w / 2) / np.tan(wc / 2)) ** (2 * chain.lowpass_order))
    np.testing.assert_allclose(y[mid], gain * x[mid], atol=2e-3 * max(gain, 0.05))


def test_chain_noise_is_the_stated_fraction_of_the_channel_range():
    chain = DynamometerChain(full_scale=1000.0, lowpass=None, noise=0.015, offset=0.0, drift=0.0, seed=1)
    x = 40.0 * np.sin(2 * np.pi * 300.0 * np.arange(50000) / FS)  # 80 N peak to peak
    y = record_chain(x, FS, chain)[:, 0]
    assert np.std(y - x) == pytest.approx(0.015 * 80.0, rel=0.03)


def test_chain_rejects_bad_settings():
    with pytest.raises(InvalidInputError, match="lowpass"):
        record_chain(np.zeros(100), FS, DynamometerChain(full_scale=10.0, lowpass=30_000.0))
    with pytest.raises(InvalidInputError, match="full_scale"):
        record_chain(np.zeros(100), FS, DynamometerChain(full_scale=0.0))


# ---- the plan ---------------------------------------------------------------------------------

def test_plan_is_of_the_kind_a_shop_records():
    d = draw_campaign("none", SEED)
    tool, op = d.nominal_system["tool"], d.operation
    assert tool["flutes"] in (2, 3, 4) and 8 <= tool["diameter_mm"] <= 16
    assert 0.24 <= op["radial_depth_mm"] / tool["diameter_mm"] <= 0.51
    assert len(d.cuts) == 49
    assert {c.workpiece for c in d.cuts} == {BLOCK, BAR}
    assert {c.temperature_degc for c in d.cuts} == {25.0, 50.0, 100.0}
    speeds = {c.spindle_speed_rpm for c in d.cuts}
    assert any(600 <= s <= 2500 for s in speeds) and any(9000 <= s <= 24000 for s in speeds)
    assert all(600 <= s <= 2500 or 9000 <= s <= 24000 for s in speeds)
    assert len({c.feed_per_tooth_mm for c in d.cuts}) == 3
    assert all(0.5 <= c.axial_depth_mm <= 4.0 for c in d.cuts)
    # the nominal model is off the truth by calibration errors only (a few up to 20 %)
    t, n = d.truth_systems[BLOCK], d.nominal_system
    for mt, mn in zip(t["machine"]["modes"], n["machine"]["modes"]):
        assert mn["frequency_hz"] == pytest.approx(mt["frequency_hz"], rel=0.031)
        assert mn["stiffness_n_per_m"] == pytest.approx(mt["stiffness_n_per_m"], rel=0.13)
    assert n["cutting"]["kt_n_per_mm2"] == pytest.approx(t["cutting"]["kt_n_per_mm2"], rel=0.16)
    # the ladders cross the nominal limit somewhere
    assert min(d.plan["nominal_blim_mm"].values()) < 2.5


def test_seeds_draw_different_campaigns_and_the_same_seed_the_same_one():
    a, b = draw_campaign("none", 1), draw_campaign("none", 2)
    assert a == draw_campaign("none", 1)
    assert (a.nominal_system, a.plan) != (b.nominal_system, b.plan)
    assert a.campaign_id != b.campaign_id
    assert [e for e, _, _ in benchmark_set(8, 0)] == list(EFFECTS)
    with pytest.raises(InvalidInputError, match="effect"):
        draw_campaign("magnetism", 1)


@pytest.mark.parametrize("effect", EFFECTS[1:])
def test_the_effect_is_in_the_truth_only_and_alone(effect):
    base, d = draw_campaign("none", SEED), draw_campaign(effect, SEED)
    assert d.nominal_system == base.nominal_system and d.cuts == base.cuts
    changed = {w for w in (BLOCK, BAR) if d.truth_systems[w] != base.truth_systems[w]}
    if effect == "workpiece_mode":
        assert changed == {BAR} and d.truth_systems[BAR]["workpiece"]["modes"][0]["frequency_hz"] == \
            d.parameters["frequency_hz"]
    elif effect == "sensor_dynamics":
        assert changed == set() and d.sensor == d.parameters
    else:
        assert changed == {BLOCK, BAR}


# ---- recorded campaigns -----------------------------------------------------------------------

def _ids(d, role=None, workpiece=None, speed=None, temperature=None):
    return [c.id for c in d.cuts if (role is None or c.role == role) and (workpiece is None or c.workpiece == workpiece)
            and (speed is None or c.spindle_speed_rpm == speed)
            and (temperature is None or c.temperature_degc == temperature)]


@pytest.fixture(scope="module")
def none_campaign():
    d = draw_campaign("none", SEED)
    ids = _ids(d, workpiece=BAR, speed=d.plan["H_mid"]) + _ids(d, role="feed", speed=d.plan["H_peak"])[:1] \
        + _ids(d, role="temperature", temperature=100.0)[:1]
    return d, ids, simulate_shop_campaign(d, cut_ids=ids)


def test_generated_campaign_reads_back_with_its_truth(none_campaign, tmp_path):
    d, ids, gen = none_campaign
    path, truth_path = write_generated(gen, tmp_path, as_zip=True)
    data = read_campaign(path)
    truth = json.loads(truth_path.read_text())
    assert [c.id for c in data.campaign.cuts] == sorted(ids) == [c["id"] for c in truth["cuts"]]
    assert truth["effect"] == "none" and truth["campaign_id"] == path.stem
    assert set(data.frfs) == {"tcp_xx", "tcp_yy"}
    for c in data.campaign.cuts:
        r = data.recordings[c.id]
        assert r.sample_rate == FS and set(r.channels) == {"Fx_N", "Fy_N"}
        assert r.channels["Fx_N"].size == 10000  # 0.2 s at 50 kHz, no idle segment
        assert c.label in ("stable", "chatter")
        lsb = truth["measurement"]["quantisation_lsb_N"]
        np.testing.assert_allclose(r.channels["Fy_N"] / lsb, np.round(r.channels["Fy_N"] / lsb), atol=1e-6)
    # the label is the ratio criterion on the stored record
    for c, t in zip(data.campaign.cuts, truth["cuts"]):
        rec = np.column_stack([data.recordings[c.id].channels[k] for k in ("Fx_N", "Fy_N")])
        lab = ratio_label(rec, FS, c.spindle_speed_rpm, d.nominal_system["tool"]["flutes"],
                          truth["measurement"]["sync_reference"])
        assert (lab["ratio"] > 0.1) == (c.label == "chatter") == (t["label"] == "chatter")


def test_a_workpiece_mode_changes_the_bar_and_leaves_the_block(none_campaign):
    d0, ids, g0 = none_campaign
    g1 = simulate_shop_campaign(draw_campaign("workpiece_mode", SEED), cut_ids=ids)
    by0 = {c["id"]: c for c in g0.truth["cuts"]}
    by1 = {c["id"]: c for c in g1.truth["cuts"]}
    bar = set(_ids(d0, workpiece=BAR))
    for cid in ids:
        if cid in bar:
            continue
        assert by1[cid]["mean_force_N"] == by0[cid]["mean_force_N"]
        assert by1[cid]["truth_stable"] == by0[cid]["truth_stable"]
    changed = [cid for cid in ids if cid in bar and
               (by1[cid]["truth_stable"], by1[cid]["label"]) != (by0[cid]["truth_stable"], by0[cid]["label"])]
    assert changed, "the bar's mode should change the verdict of some bar cut"


def test_sensor_dynamics_change_spectra_but_not_the_truth_verdicts(none_campaign):
    d0, ids, g0 = none_campaign
    d1 = draw_campaign("sensor_dynamics", SEED)
    g1 = simulate_shop_campaign(d1, cut_ids=ids)
    f_s, zeta = d1.sensor["frequency_hz"], d1.sensor["damping_ratio"]
    for t0, t1 in zip(g0.truth["cuts"], g1.truth["cuts"]):
        assert t1["truth_stable"] == t0["truth_stable"]
        assert t1["sims_clean"] == t0["sims_clean"]
    # on a stable cut the tooth harmonic nearest the resonance is amplified by |H(f)| of the
    # second-order sensor, an analytic transfer, within the noise of the record
    cid = next(t["id"] for t in g0.truth["cuts"] if t["truth_stable"] and t["role"] == "feed")
    cut = next(c for c in d1.cuts if c.id == cid)
    tooth = cut.spindle_speed_rpm / 60.0 * d1.nominal_system["tool"]["flutes"]
    k = max(1, int(round(f_s / tooth)))
    r = k * tooth / f_s
    gain = 1.0 / abs(1 - r**2 + 2j * zeta * r)
    amps = []
    for g in (g0, g1):
        x = g.data.recordings[cid].channels["Fy_N"]
        freq, amp = amplitude_spectrum(x, FS)
        amps.append(amp[np.argmin(np.abs(freq - k * tooth)) + np.arange(-2, 3)].max())
    assert amps[1] / amps[0] == pytest.approx(gain, rel=0.1)
    assert abs(gain - 1) > 0.2  # the resonance is close enough to a harmonic to matter


def test_temperature_softening_scales_the_forces_at_100_degc(none_campaign):
    d0, ids, g0 = none_campaign
    d1 = draw_campaign("temperature_softening", SEED)
    cid = _ids(d0, role="temperature", temperature=100.0)[0]
    g1 = simulate_shop_campaign(d1, cut_ids=[cid])
    f0 = np.array(next(c for c in g0.truth["cuts"] if c["id"] == cid)["mean_force_N"])
    f1 = np.array(g1.truth["cuts"][0]["mean_force_N"])
    factor = (0.04 * 100.0) ** (-d1.parameters["exponent_b"])  # (c T)^(-b), seed paper eq. (9)
    np.testing.assert_allclose(f1, factor * f0, rtol=0.02)
