"""The recording features of the time-domain diagnosis (ratio criterion on whole revolutions)."""

import numpy as np
import pytest

from solver.diagnose.features import cut_features, window_length

FS = 50_000.0
FLUTES = 4


def _signal(rpm, extra=(), noise=0.0, seconds=0.2, seed=0):
    """Two channels: tooth harmonics of a 4-flute cutter plus ``extra`` (freq [Hz], amplitude [N])."""
    t = np.arange(int(seconds * FS)) / FS
    tooth = FLUTES * rpm / 60.0
    x = 20.0 + sum(10.0 / k * np.cos(2 * np.pi * k * tooth * t + k) for k in range(1, 6))
    y = -30.0 + sum(6.0 / k * np.sin(2 * np.pi * k * tooth * t) for k in range(1, 6))
    for f, a in extra:
        x = x + a * np.cos(2 * np.pi * f * t + 0.3)
    rng = np.random.default_rng(seed)
    drift = 0.5 + 2.0 * t  # DC offset and linear drift
    return np.column_stack([x + drift, y + drift]) + noise * rng.normal(size=(t.size, 2))


@pytest.mark.parametrize("rpm", [600.0, 970.0, 17040.0])
def test_pure_tooth_harmonics_are_stable_at_any_speed(rpm):
    # 600 rpm with a 0.2 s record: two revolutions, harmonics two bins apart
    f = cut_features(_signal(rpm), FS, rpm / 60.0, FLUTES, 2 * FLUTES)
    assert not f.chatter
    assert f.ratio < 0.01  # samples per revolution need not be whole: a little leakage


@pytest.mark.parametrize("rpm", [600.0, 970.0, 17040.0])
def test_a_tone_off_the_harmonics_is_chatter_at_its_frequency(rpm):
    spindle = rpm / 60.0
    fc = (round(1460.0 / spindle) + 0.5) * spindle  # between two spindle harmonics
    f = cut_features(_signal(rpm, [(fc, 2.0)]), FS, spindle, FLUTES, 2 * FLUTES)
    assert f.chatter
    n, revs = window_length(int(0.2 * FS), FS, spindle)
    assert abs(f.chatter_freq - fc) <= FS / n  # within one bin
    # a rectangular window loses at most 36 % of a tone between bins: 2 N over the 10 N harmonic
    assert 0.2 * 0.6 <= f.ratio <= 0.2 * 1.05


def test_spindle_harmonics_count_as_forced_only_when_asked():
    rpm = 1670.0
    sig = _signal(rpm, [(rpm / 60.0, 3.0)])  # once per revolution, as runout gives
    assert cut_features(sig, FS, rpm / 60.0, FLUTES, 8, spindle_forced=False).chatter
    assert not cut_features(sig, FS, rpm / 60.0, FLUTES, 8, spindle_forced=True).chatter


def test_mean_force_harmonics_and_noise_are_recovered():
    rpm, sigma = 15720.0, 0.8
    f = cut_features(_signal(rpm, noise=sigma), FS, rpm / 60.0, FLUTES, 2 * FLUTES)
    # the mean includes the offset and half the drift over the window (no idle segment to remove them)
    n, _ = window_length(int(0.2 * FS), FS, rpm / 60.0)
    t_mid = (int(0.2 * FS) - n / 2) / FS
    assert f.mean_force[0] == pytest.approx(20.5 + 2.0 * t_mid, abs=0.05)
    assert f.harmonics[0, FLUTES - 1] == pytest.approx(10.0, rel=0.02)  # first tooth harmonic
    assert f.harmonics[1, 2 * FLUTES - 1] == pytest.approx(3.0, rel=0.05)
    assert f.harmonics[0, 0] < 0.1  # no runout
    np.testing.assert_allclose(f.noise, sigma, rtol=0.1)


def test_a_record_that_starts_with_the_entry_ramp_is_judged_after_it():
    rpm = 17040.0
    sig = _signal(rpm)
    ramp = np.clip(np.arange(sig.shape[0]) / (0.03 * FS), 0.0, 1.0)[:, None]
    f = cut_features(sig * ramp, FS, rpm / 60.0, FLUTES, 2 * FLUTES)
    assert not f.chatter and f.ratio < 0.01
    full = cut_features(sig, FS, rpm / 60.0, FLUTES, 2 * FLUTES)
    assert f.harmonics[0, FLUTES - 1] == pytest.approx(full.harmonics[0, FLUTES - 1], rel=0.02)


def test_idle_time_after_the_cut_is_left_out():
    rpm = 17040.0
    sig = _signal(rpm, noise=0.05)
    sig[int(0.15 * FS):] = sig[int(0.15 * FS):] * 0.0 + 3.0  # the tool has left: offset only
    f = cut_features(sig, FS, rpm / 60.0, FLUTES, 2 * FLUTES)
    assert not f.chatter
    assert f.harmonics[0, FLUTES - 1] == pytest.approx(10.0, rel=0.03)
