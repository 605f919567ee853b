"""Chatter indicators of a simulated cut.

Two independent views of the same question:

- the seed paper's ratio criterion on the force spectrum (section 2.3.2, after Sims): largest
  amplitude at a non-forced frequency over the largest tooth-harmonic amplitude, above 0.10 is
  chatter (:func:`solver.identify.chatter.chatter_ratio`);
- once-per-period sampling (Insperger & Stepan's Poincare section of the periodic orbit): for a
  stable cut the samples converge to a fixed point, so their successive differences decay like
  |mu|^n; they grow when a Floquet multiplier leaves the unit circle (Hopf or flip).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..identify.chatter import chatter_ratio

#: a channel whose tooth-harmonic content is below this fraction of the other's is not judged
MIN_TOOTH_SHARE = 0.1
#: tooth harmonics and chatter peaks reported
N_TOOTH_PEAKS = 12
N_CHATTER_PEAKS = 6


@dataclass(frozen=True)
class SpectrumPeak:
    """A peak of the force spectrum.

    Parameters
    ----------
    freq : float
        [Hz].
    amplitude : float
        [N].
    kind : str
        ``"tooth"`` (a tooth-passing harmonic) or ``"chatter"``.
    """

    freq: float
    amplitude: float
    kind: str


@dataclass(frozen=True)
class SpectrumIndicators:
    """Ratio criterion on the in-plane forces (the channel with the larger ratio is reported)."""

    ratio: float
    chatter_freq: float
    channel: str
    freq: np.ndarray
    amplitude: np.ndarray
    peaks: tuple[SpectrumPeak, ...]


@dataclass(frozen=True)
class GrowthIndicator:
    """Growth of the once-per-period deviations.

    Parameters
    ----------
    growth : float
        (RMS over the last quarter of the samples + floor) over (RMS over the quarter before +
        floor) [-].
    multiplier : float
        ``growth`` per period, an estimate of the largest |mu| [-].
    late_rms, floor : float
        RMS of the last quarter and the level below which the samples count as converged [m].
    """

    growth: float
    multiplier: float
    late_rms: float
    floor: float


def spectrum_indicators(forces: np.ndarray, sample_rate: float, tooth_freq: float,
                        spindle_freq: float) -> SpectrumIndicators:
    """The ratio criterion on Fx and Fy and the peaks of the spectrum that decides it.

    Parameters
    ----------
    forces : ndarray, shape (n, 2)
        Fx, Fy on the workpiece [N].
    sample_rate : float
        [Hz].
    tooth_freq, spindle_freq : float
        Tooth-passing and spindle frequency [Hz].

    Returns
    -------
    SpectrumIndicators
    """
    results = [chatter_ratio(forces[:, i], sample_rate, tooth_freq, spindle_freq) for i in range(2)]
    top = max(r.tooth_amplitude for r in results)
    judged = [i for i, r in enumerate(results) if r.tooth_amplitude >= MIN_TOOTH_SHARE * top] or [0]
    best = max(judged, key=lambda i: results[i].ratio)
    r = results[best]
    ratio = r.ratio if np.isfinite(r.ratio) else 0.0
    return SpectrumIndicators(
        ratio=float(ratio),
        chatter_freq=float(r.chatter_freq),
        channel=("Fx", "Fy")[best],
        freq=r.freq,
        amplitude=r.amplitude,
        peaks=find_peaks(r.freq, r.amplitude, tooth_freq, spindle_freq),
    )


def find_peaks(freq: np.ndarray, amplitude: np.ndarray, tooth_freq: float,
               spindle_freq: float, tolerance_bins: int = 3) -> tuple[SpectrumPeak, ...]:
    """The largest tooth harmonics and the largest chatter (non-forced) local maxima.

    Parameters
    ----------
    freq, amplitude : ndarray
        Amplitude spectrum [Hz], [N].
    tooth_freq, spindle_freq : float
        [Hz].
    tolerance_bins : int
        Half-width of the band attributed to a forced harmonic [bins].

    Returns
    -------
    tuple of SpectrumPeak
        Tooth peaks first, then chatter peaks, each by decreasing amplitude.
    """
    if freq.size < 3:
        return ()
    df = freq[1] - freq[0]
    tol = tolerance_bins * df
    peaks = []
    k_max = int(freq[-1] // tooth_freq)
    tooth = []
    for k in range(1, k_max + 1):
        band = np.abs(freq - k * tooth_freq) <= tol
        if band.any():
            i = np.flatnonzero(band)[np.argmax(amplitude[band])]
            tooth.append(SpectrumPeak(float(k * tooth_freq), float(amplitude[i]), "tooth"))
    tooth.sort(key=lambda p: -p.amplitude)
    peaks += tooth[:N_TOOTH_PEAKS]
    kk = np.maximum(np.rint(freq / spindle_freq), 1.0)
    forced = (np.abs(freq - kk * spindle_freq) <= tol) | (freq < 0.5 * spindle_freq)
    local = np.zeros(freq.size, dtype=bool)
    local[1:-1] = (amplitude[1:-1] >= amplitude[:-2]) & (amplitude[1:-1] > amplitude[2:])
    cand = np.flatnonzero(local & ~forced)
    top = tooth[0].amplitude if tooth else float(amplitude.max())
    cand = cand[amplitude[cand] > 1e-3 * top]
    cand = cand[np.argsort(-amplitude[cand])][:N_CHATTER_PEAKS]
    peaks += [SpectrumPeak(float(freq[i]), float(amplitude[i]), "chatter") for i in cand]
    return tuple(peaks)


def growth_indicator(samples: np.ndarray, floor: float) -> GrowthIndicator:
    """Growth of the successive differences of once-per-period samples.

    Parameters
    ----------
    samples : ndarray, shape (p, d)
        State sampled once per forcing period [m].
    floor : float
        Deviations below this level count as converged [m].

    Returns
    -------
    GrowthIndicator
    """
    d = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    n = d.size
    if n < 8:
        return GrowthIndicator(growth=0.0, multiplier=0.0, late_rms=0.0, floor=floor)
    q = n // 4
    early = d[n - 2 * q : n - q]
    late = d[n - q :]
    rms_e = float(np.sqrt(np.mean(early**2)))
    rms_l = float(np.sqrt(np.mean(late**2)))
    # the floor regularises the ratio: a converged cut (both windows at round-off) reads 1, not noise
    growth = min((rms_l + floor) / (rms_e + floor), 1e12)
    multiplier = growth ** (1.0 / q) if growth > 0 else 0.0
    return GrowthIndicator(growth=float(growth), multiplier=float(multiplier), late_rms=rms_l, floor=floor)


def vibration_chatter_freq(displacement: np.ndarray, sample_rate: float, tooth_freq: float,
                           spindle_freq: float) -> float:
    """Frequency of the largest non-forced component of the vibration.

    Parameters
    ----------
    displacement : ndarray, shape (n, d)
        Relative tool-workpiece displacement, one column per direction [m].
    sample_rate, tooth_freq, spindle_freq : float
        [Hz].

    Returns
    -------
    float
        [Hz]; NaN when the signal is too short or has no non-forced component.
    """
    best_amp, best_f = 0.0, float("nan")
    if displacement.shape[0] < 64:
        return best_f
    for i in range(displacement.shape[1]):
        r = chatter_ratio(displacement[:, i], sample_rate, tooth_freq, spindle_freq)
        if r.chatter_amplitude > best_amp:
            best_amp, best_f = r.chatter_amplitude, r.chatter_freq
    return float(best_f)
