"""Chatter indicators of a force signal: the seed paper's spectrum-ratio criterion.

The seed paper (section 2.3.2, after Sims) classifies a cut as chatter when the largest force
amplitude at a frequency that is not forced by the cutter's rotation exceeds 10 % of the largest
amplitude at a tooth-passing harmonic. Forced components are the harmonics of the tooth-passing
frequency and, with runout or uneven pitch, of the spindle frequency; everything else is chatter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError

#: the seed paper's threshold on the ratio
CHATTER_THRESHOLD = 0.10


@dataclass(frozen=True)
class ChatterIndicator:
    """Result of the ratio criterion.

    Parameters
    ----------
    ratio : float
        Largest non-forced amplitude over the largest tooth-harmonic amplitude [-].
    chatter : bool
        ``ratio > threshold``.
    chatter_freq : float
        Frequency of the largest non-forced peak [Hz] (NaN if the spectrum has none).
    tooth_amplitude : float
        Largest tooth-harmonic amplitude [signal unit].
    chatter_amplitude : float
        Largest non-forced amplitude [signal unit].
    freq : ndarray
        Frequencies of the amplitude spectrum [Hz].
    amplitude : ndarray
        Single-sided amplitude spectrum [signal unit].
    """

    ratio: float
    chatter: bool
    chatter_freq: float
    tooth_amplitude: float
    chatter_amplitude: float
    freq: np.ndarray
    amplitude: np.ndarray


def amplitude_spectrum(signal: np.ndarray, sample_rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Single-sided amplitude spectrum with a Hann window (amplitude-corrected), linear trend removed.

    Parameters
    ----------
    signal : ndarray
        Samples [any unit].
    sample_rate : float
        Sampling rate [Hz].

    Returns
    -------
    freq : ndarray
        [Hz].
    amplitude : ndarray
        Amplitude of each sinusoidal component [signal unit].
    """
    x = np.asarray(signal, dtype=float)
    n = x.size
    t = np.arange(n)
    # a linear trend (DC drift of a charge amplifier) would leak into the low-frequency bins
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    w = np.hanning(n)
    spec = np.fft.rfft(x * w)
    amplitude = 2.0 * np.abs(spec) / w.sum()
    freq = np.fft.rfftfreq(n, 1.0 / sample_rate)
    return freq, amplitude


def chatter_ratio(
    signal: np.ndarray,
    sample_rate: float,
    tooth_freq: float,
    spindle_freq: float | None = None,
    threshold: float = CHATTER_THRESHOLD,
    trim: float = 0.1,
    tolerance_bins: int = 3,
    min_freq: float | None = None,
) -> ChatterIndicator:
    """The seed paper's ratio criterion on one force signal.

    Parameters
    ----------
    signal : ndarray
        Force samples [N] (any unit: the ratio is dimensionless).
    sample_rate : float
        Sampling rate [Hz].
    tooth_freq : float
        Tooth-passing frequency [Hz].
    spindle_freq : float, optional
        Spindle rotation frequency [Hz]; its harmonics count as forced too (runout, uneven pitch).
        Default: ``tooth_freq`` (only tooth harmonics are forced).
    threshold : float
        Ratio above which the cut is chatter (seed paper: 0.10).
    trim : float
        Fraction of the signal dropped at each end (tool entry and exit transients) [-].
    tolerance_bins : int
        Half-width, in frequency bins, of the band around each forced harmonic that is attributed
        to it (window main lobe plus speed uncertainty).
    min_freq : float, optional
        Components below this frequency are ignored (drift) [Hz]; default half the spindle frequency.

    Returns
    -------
    ChatterIndicator
    """
    x = np.asarray(signal, dtype=float)
    if x.ndim != 1 or x.size < 16:
        raise InvalidInputError("signal", f"{x.size} samples", "a 1-D signal of at least 16 samples")
    if not np.all(np.isfinite(x)):
        raise InvalidInputError("signal", "non-finite samples", "finite numbers")
    if not sample_rate > 0:
        raise InvalidInputError("sample_rate", sample_rate, "> 0")
    if not tooth_freq > 0:
        raise InvalidInputError("tooth_freq", tooth_freq, "> 0")
    spindle_freq = tooth_freq if spindle_freq is None else spindle_freq
    cut = int(trim * x.size)
    x = x[cut : x.size - cut] if x.size - 2 * cut >= 16 else x
    freq, amp = amplitude_spectrum(x, sample_rate)
    df = freq[1] - freq[0]
    lo = 0.5 * spindle_freq if min_freq is None else min_freq

    # distance of each bin to the nearest spindle harmonic (tooth harmonics are spindle harmonics)
    forced = _near_harmonic(freq, spindle_freq, tolerance_bins * df)
    tooth = _near_harmonic(freq, tooth_freq, tolerance_bins * df) & (freq >= lo)
    if tooth.any():
        tooth_amp, _ = _peak(amp, int(np.argmax(np.where(tooth, amp, -1.0))), df)
    else:
        tooth_amp = 0.0
    free = (~forced) & (freq >= lo)
    if free.any():
        k = int(np.argmax(np.where(free, amp, -1.0)))
        chat_amp, shift = _peak(amp, k, df)
        chat_f = float(freq[k] + shift)
    else:
        chat_amp, chat_f = 0.0, float("nan")
    ratio = chat_amp / tooth_amp if tooth_amp > 0 else (np.inf if chat_amp > 0 else 0.0)
    return ChatterIndicator(
        ratio=float(ratio),
        chatter=bool(ratio > threshold),
        chatter_freq=chat_f,
        tooth_amplitude=tooth_amp,
        chatter_amplitude=chat_amp,
        freq=freq,
        amplitude=amp,
    )


def _peak(amp: np.ndarray, k: int, df: float) -> tuple[float, float]:
    """Amplitude and frequency offset [Hz] of the sinusoid behind Hann-window bin ``k``.

    Corrects the scalloping loss (up to 15 % for a sinusoid between bins) from the ratio of the
    two largest bins (Grandke 1983, IEEE Trans. Instrum. Meas. 32:350-355, Hann window case).
    """
    if k <= 0 or k >= amp.size - 1 or amp[k] <= 0:
        return float(amp[k]), 0.0
    side = 1 if amp[k + 1] >= amp[k - 1] else -1
    alpha = amp[k + side] / amp[k]
    delta = (2 * alpha - 1) / (alpha + 1)
    if not 0 < delta < 1:
        return float(amp[k]), 0.0
    gain = np.pi * delta * (1 - delta**2) / np.sin(np.pi * delta)
    return float(amp[k] * gain), float(side * delta * df)


def _near_harmonic(freq: np.ndarray, base: float, tol: float) -> np.ndarray:
    k = np.maximum(np.rint(freq / base), 1.0)
    return np.abs(freq - k * base) <= tol
