"""The seed paper's ratio criterion on signals whose spectrum is known by construction."""

import numpy as np
import pytest

from solver.errors import InvalidInputError
from solver.identify.chatter import CHATTER_THRESHOLD, amplitude_spectrum, chatter_ratio

FS = 50_000.0


def _signal(tooth_hz, chatter_hz, chatter_amp, seconds=1.0, drift=0.0, spike=0.0):
    t = np.arange(int(FS * seconds)) / FS
    x = 100.0 + 40.0 * np.cos(2 * np.pi * tooth_hz * t) + 15.0 * np.cos(2 * np.pi * 2 * tooth_hz * t + 0.3)
    x += chatter_amp * np.sin(2 * np.pi * chatter_hz * t)
    x += drift * t
    if spike:
        x[: int(0.05 * x.size)] += spike  # entry transient
    return x


def test_amplitude_spectrum_reads_sinusoid_amplitude():
    # a bin-centred sinusoid: the Hann amplitude correction gives its amplitude to < 0.1 %
    t = np.arange(50_000) / FS
    f, a = amplitude_spectrum(3.0 * np.sin(2 * np.pi * 1000.0 * t), FS)
    k = np.argmin(abs(f - 1000.0))
    assert a[k] == pytest.approx(3.0, rel=1e-3)


@pytest.mark.parametrize("amp, chatter", [(2.0, False), (6.0, True), (20.0, True)])
def test_ratio_is_chatter_amplitude_over_largest_tooth_harmonic(amp, chatter):
    ind = chatter_ratio(_signal(287.0, 2834.0, amp), FS, tooth_freq=287.0)
    # largest tooth harmonic has amplitude 40; leakage of the Hann window keeps the ratio within 3 %
    assert ind.ratio == pytest.approx(amp / 40.0, rel=0.03)
    assert ind.chatter is chatter
    assert ind.chatter_freq == pytest.approx(2834.0, abs=2.0)


def test_stable_signal_has_small_ratio_despite_drift_and_entry_transient():
    ind = chatter_ratio(_signal(287.0, 2834.0, 0.0, drift=50.0, spike=80.0), FS, tooth_freq=287.0)
    assert ind.ratio < 0.02
    assert not ind.chatter


def test_spindle_harmonics_are_forced_not_chatter():
    # 2 flutes with runout: the spindle frequency (tooth/2) is forced, not chatter
    t = np.arange(int(FS)) / FS
    x = 40 * np.cos(2 * np.pi * 600.0 * t) + 10 * np.cos(2 * np.pi * 300.0 * t)
    assert chatter_ratio(x, FS, tooth_freq=600.0, spindle_freq=300.0).ratio < 0.01
    assert chatter_ratio(x, FS, tooth_freq=600.0).ratio == pytest.approx(0.25, rel=0.03)


def test_threshold_is_the_seed_papers():
    assert CHATTER_THRESHOLD == 0.10


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(signal=np.ones(4), sample_rate=FS, tooth_freq=100.0), "signal"),
        (dict(signal=np.r_[np.ones(100), np.nan], sample_rate=FS, tooth_freq=100.0), "signal"),
        (dict(signal=np.ones(100), sample_rate=0.0, tooth_freq=100.0), "sample_rate"),
        (dict(signal=np.ones(100), sample_rate=FS, tooth_freq=-1.0), "tooth_freq"),
    ],
)
def test_invalid_input_names_the_field(kwargs, field):
    with pytest.raises(InvalidInputError) as err:
        chatter_ratio(**kwargs)
    assert err.value.field == field
