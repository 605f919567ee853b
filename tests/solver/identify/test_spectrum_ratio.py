"""The spectrum-ratio criterion on whole revolutions, on dynamometer-like records of known content.

Forces come from the closed-form rigid-cut law (:func:`rigid_cut_forces`, 4 flutes, half
immersion) through a measurement chain like a shop's: 0.2 s at 50 kHz with white noise, a DC
offset, a linear drift and 16-bit quantisation over a 1000 N range, no idle time. The reference
tooth-harmonic amplitude is computed independently, by projecting the clean force sampled over
one revolution on the harmonic (a Riemann sum on 20 000 points, exact for a trigonometric
polynomial of lower order than the point count and within 1e-4 for this force).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import InvalidInputError
from solver.identify.calibrate import channel_noise
from solver.identify.chatter import (
    CHATTER_THRESHOLD,
    SYNC_EXCESS_FACTOR,
    chatter_ratio,
    spectrum_ratio,
    sync_reference,
)
from solver.identify.coefficients import rigid_cut_forces

FS = 50_000.0
FLUTES = 4
K = np.array([800e6, 250e6, 0.0, 0.0, 0.0, 0.0])
ENTRY, EXIT = np.pi / 2, np.pi  # 50 % down milling


def _clean(t, rpm, depth=1e-3, feed=1e-4):
    # a start between samples: at some speeds the samples fall exactly on the exit angle, where
    # rounding would switch a tooth on or off from one revolution to the next
    return rigid_cut_forces(t + 0.37 / FS, rpm / 60.0, FLUTES, depth, feed, ENTRY, EXIT, K)[:2]


def _tooth_reference(rpm, depth=1e-3, feed=1e-4):
    """Largest tooth-harmonic amplitude of the force vector, by projection over one revolution."""
    f = rpm / 60.0
    t = np.arange(20_000) / 20_000 / f
    F = _clean(t, rpm, depth, feed)
    best = 0.0
    for j in range(1, 30):
        w = np.exp(-2j * np.pi * j * FLUTES * f * t)
        amp = 2 * np.abs(F @ w) / t.size
        best = max(best, float(np.hypot(*amp)))
    return best


def _record(rpm, extra=None, seconds=0.2, seed=0, noise=0.3, offset=2.0, drift=2.0, lsb=1000 / 2**15):
    """Two channels as a dynamometer records them; ``extra(t)`` adds components (2, n)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * FS)) / FS
    F = _clean(t, rpm)
    if extra is not None:
        F = F + extra(t)
    out = {}
    for q, name in enumerate(("Fx_N", "Fy_N")):
        x = F[q] + offset * rng.uniform(-1, 1) + drift * rng.uniform(-1, 1) * t / seconds
        x = x + noise * rng.standard_normal(t.size)
        out[name] = np.round(x / lsb) * lsb
    return out


def _sine(freq, amp, phase=(0.3, 1.1), weights=(0.8, 0.6)):
    return lambda t: np.array([w * amp * np.sin(2 * np.pi * freq * t + p) for w, p in zip(weights, phase)])


@pytest.mark.parametrize("rpm", [600.0, 900.0, 1180.0, 2500.0, 15000.0])
def test_stable_cut_is_stable_at_every_speed(rpm):
    # offset and drift reach 2 N against a ~40 N tooth harmonic; without drift removal the
    # leakage of a 2 N ramp into the lowest bins alone gives a ratio of ~0.03
    f = spectrum_ratio(_record(rpm), FS, rpm / 60.0, FLUTES)
    assert f.label == "stable" and f.ratio < 0.02
    assert f.tooth_amplitude == pytest.approx(_tooth_reference(rpm), rel=0.01)
    assert f.revolutions == int(0.2 * rpm / 60.0 + 1e-9)


@pytest.mark.parametrize("rpm, chatter_hz", [(600.0, 1305.0), (900.0, 1505.0), (1180.0, 2345.0), (15000.0, 2345.0)])
def test_chatter_amplitude_over_tooth_harmonic_on_whole_revolutions(rpm, chatter_hz):
    # a chatter component on a bin of the whole-revolution spectrum (k / T for the analysed T):
    # the ratio is its force-vector amplitude over the reference tooth amplitude
    n_rev = int(0.2 * rpm / 60.0 + 1e-9)
    df = (rpm / 60.0) / n_rev
    chatter_hz = round(chatter_hz / df) * df
    ref = _tooth_reference(rpm)
    amp = 0.3 * ref
    f = spectrum_ratio(_record(rpm, _sine(chatter_hz, amp)), FS, rpm / 60.0, FLUTES)
    assert f.label == "chatter"
    assert f.ratio == pytest.approx(0.3, rel=0.03)
    # the analysed length is a whole number of samples: bins within 1e-4 of k / T
    assert f.chatter_freq == pytest.approx(chatter_hz, rel=1e-4)


def test_600_rpm_short_record_is_no_longer_all_forced():
    # at 600 rpm a 0.2 s record holds two revolutions: spindle harmonics two bins apart of the
    # Hann spectrum, closer than twice the default 3-bin tolerance; the band criterion then read
    # every bin as forced (ratio 0). Both entry points now read it on whole revolutions.
    rpm = 600.0
    x = _record(rpm, _sine(1305.0, 0.3 * _tooth_reference(rpm)))
    assert spectrum_ratio(x, FS, rpm / 60.0, FLUTES).label == "chatter"
    legacy = chatter_ratio(x["Fx_N"], FS, FLUTES * rpm / 60.0, rpm / 60.0)
    assert legacy.ratio > CHATTER_THRESHOLD and legacy.chatter


def test_off_bin_chatter_keeps_the_rectangular_windows_scalloping_bound():
    # a chatter frequency half-way between bins loses at most 1 - 2/pi of its amplitude
    rpm = 900.0
    ref = _tooth_reference(rpm)
    f = spectrum_ratio(_record(rpm, _sine(1507.5, 0.5 * ref)), FS, rpm / 60.0, FLUTES)
    assert 0.5 * 2 / np.pi * 0.97 < f.ratio <= 0.5 * 1.01


def test_ratio_does_not_depend_on_the_dynamometer_axes():
    # the force-vector amplitude: rotating both channels by any angle leaves the ratio unchanged
    rpm = 1180.0
    x = _record(rpm, _sine(2345.0, 5.0), noise=0.0, offset=0.0, drift=0.0, lsb=1e-9)
    a = np.radians(37.0)
    rot = {"Fx_N": np.cos(a) * x["Fx_N"] - np.sin(a) * x["Fy_N"], "Fy_N": np.sin(a) * x["Fx_N"] + np.cos(a) * x["Fy_N"]}
    r0 = spectrum_ratio(x, FS, rpm / 60.0, FLUTES).ratio
    assert spectrum_ratio(rot, FS, rpm / 60.0, FLUTES).ratio == pytest.approx(r0, rel=1e-9)


def test_once_per_revolution_content_counts_only_well_above_the_calibration_cuts():
    # runout-like content at the spindle frequency, 40 % of the tooth harmonic on every cut
    rpm = 1500.0
    ref = _tooth_reference(rpm)
    runout = _sine(rpm / 60.0, 0.4 * ref)
    calib = [spectrum_ratio(_record(rpm, runout, seed=s), FS, rpm / 60.0, FLUTES) for s in range(3)]
    # without a reference every non-tooth bin counts: a shop would not call these chatter
    assert all(c.label == "chatter" and c.ratio_sync == pytest.approx(0.4, rel=0.03) for c in calib)
    sref = sync_reference(calib)
    assert sref == pytest.approx(0.4, rel=0.03)
    stable = spectrum_ratio(_record(rpm, runout, seed=7), FS, rpm / 60.0, FLUTES, sync_reference=sref)
    assert stable.label == "stable" and stable.rule == "asynchronous"
    # asynchronous chatter is still chatter
    both = lambda t: runout(t) + _sine(2345.0, 0.2 * ref)(t)  # noqa: E731
    assert spectrum_ratio(_record(rpm, both), FS, rpm / 60.0, FLUTES, sync_reference=sref).label == "chatter"
    # once-per-revolution content grown well above the calibration cuts' counts
    grown = _sine(2 * rpm / 60.0, 1.2 * SYNC_EXCESS_FACTOR * 0.4 * ref)
    g = spectrum_ratio(_record(rpm, grown), FS, rpm / 60.0, FLUTES, sync_reference=sref)
    assert g.label == "chatter" and g.chatter_freq == pytest.approx(2 * rpm / 60.0)


def test_no_reference_without_once_per_revolution_content():
    rpm = 1500.0
    calib = [spectrum_ratio(_record(rpm, seed=s), FS, rpm / 60.0, FLUTES) for s in range(3)]
    assert sync_reference(calib) is None


def test_harmonic_features_and_noise_level():
    rpm = 12000.0
    x = _record(rpm, noise=0.5, lsb=1e-6)
    f = spectrum_ratio(x, FS, rpm / 60.0, FLUTES)
    # every fourth spindle harmonic is a tooth harmonic, with the same amplitude
    for c in ("Fx_N", "Fy_N"):
        np.testing.assert_allclose(f.spindle_harmonics[c][FLUTES - 1::FLUTES][:5], f.tooth_harmonics[c][:5])
    t = np.arange(200_000) / 200_000 / (rpm / 60.0)
    mean = _clean(t, rpm).mean(axis=1)
    # the mean force includes the offset and half the drift (up to 2 + 1 N): no better is possible
    assert abs(f.mean_force["Fx_N"] - mean[0]) < 3.1 and abs(f.mean_force["Fy_N"] - mean[1]) < 3.1
    noise = channel_noise(FS, f)
    assert noise["Fx_N"] == pytest.approx(0.5, rel=0.1) and noise["Fy_N"] == pytest.approx(0.5, rel=0.1)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(channels={"Vx": np.ones(100)}), "signals"),
        (dict(channels={"Fx_N": np.r_[np.ones(9999), np.nan]}), "signals.Fx_N"),
        (dict(channels={"Fx_N": np.ones(100)}), "signals"),  # shorter than one revolution
        (dict(channels={"Fx_N": np.ones(10000)}, spindle_freq=0.0), "spindle_freq"),
        (dict(channels={"Fx_N": np.ones(10000)}, flutes=0), "flutes"),
        (dict(channels={"Fx_N": np.ones(10000), "Fy_N": np.ones(10)}), "signals.Fy_N"),
    ],
)
def test_invalid_input_names_the_field(kwargs, field):
    args = dict(sample_rate=FS, spindle_freq=25.0, flutes=FLUTES) | kwargs
    with pytest.raises(InvalidInputError) as err:
        spectrum_ratio(**args)
    assert err.value.field == field
