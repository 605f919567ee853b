"""Features of one force recording, the same code for a measured and a simulated one.

Every feature is taken over a whole number of spindle revolutions at the end of the record, so
that every spindle (and tooth) harmonic falls on a frequency bin and a rectangular window leaks
none of them into the bins between: the ratio criterion works at any speed, 600 rpm with a 0.2 s
record (two revolutions) included.

- label and chatter frequency: the spectrum-ratio criterion (largest amplitude off the forced
  harmonics over the largest tooth harmonic, threshold 0.10); forced are the tooth harmonics, and
  the spindle harmonics too where ``spindle_forced`` (runout, uneven pitch);
- mean force of each channel over the window [N];
- amplitudes of each channel at spindle orders 1..K [N];
- the white-noise level of each channel, from the median power of the bins off every spindle
  harmonic below the anti-alias band [N].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..identify.chatter import CHATTER_THRESHOLD

#: the noise floor is read below this fraction of the sample rate (under an anti-alias filter)
NOISE_BAND = 0.3
#: components below this many spindle frequencies are drift, not chatter
MIN_ORDER = 0.5


@dataclass(frozen=True)
class CutFeatures:
    """Features of one two-channel force record.

    Parameters
    ----------
    ratio : float
        Spectrum-ratio criterion [-].
    chatter : bool
        ``ratio > threshold``.
    chatter_freq : float
        Frequency of the largest non-forced component [Hz] (NaN if stable).
    peak_freq : float
        Frequency of the largest non-forced component, stable or not [Hz] (NaN if none).
    mean_force : ndarray, shape (2,)
        Mean of Fx, Fy over the window [N].
    harmonics : ndarray, shape (2, K)
        Amplitudes of Fx, Fy at spindle orders 1..K [N].
    noise : ndarray, shape (2,)
        White-noise standard deviation of each channel [N].
    revolutions : int
        Revolutions in the window.
    earlier : tuple of CutFeatures
        A simulated cut's features of the records that start after fractions of its warm-up
        (:data:`solver.diagnose.simulated.EARLY_WARMUP`), in that order (where the cut is too
        short for one, this record's features); empty for a recording.
    """

    ratio: float
    chatter: bool
    chatter_freq: float
    peak_freq: float
    mean_force: np.ndarray
    harmonics: np.ndarray
    noise: np.ndarray
    revolutions: int
    earlier: tuple = ()

    @property
    def label(self) -> str:
        return "chatter" if self.chatter else "stable"


def window_length(n: int, sample_rate: float, spindle_freq: float) -> tuple[int, int]:
    """Samples and revolutions of the longest whole number of revolutions within ``n`` samples
    (at least one revolution if the record holds one)."""
    per_rev = sample_rate / spindle_freq
    revs = max(1, int(n // per_rev))
    return min(n, int(round(revs * per_rev))), revs


def cut_features(forces: np.ndarray, sample_rate: float, spindle_freq: float, flutes: int,
                 orders: int, spindle_forced: bool = False,
                 threshold: float = CHATTER_THRESHOLD) -> CutFeatures:
    """Features of ``forces`` (n, 2) recorded at ``sample_rate`` [Hz] of a cut at ``spindle_freq`` [Hz].

    Parameters
    ----------
    forces : ndarray, shape (n, 2)
        Fx, Fy [N].
    sample_rate : float
        [Hz].
    spindle_freq : float
        Spindle rotation frequency [Hz].
    flutes : int
        Teeth of the cutter (the tooth frequency is ``flutes * spindle_freq``).
    orders : int
        Spindle orders of ``harmonics``.
    spindle_forced : bool
        Whether spindle harmonics count as forced in the ratio criterion.
    threshold : float
        Ratio above which a cut is chatter.

    Returns
    -------
    CutFeatures
    """
    x = np.asarray(forces, dtype=float)
    start, stop = _engaged(x, sample_rate, spindle_freq)
    x = x[start:stop]
    n, revs = window_length(x.shape[0], sample_rate, spindle_freq)
    seg = x[-n:]
    mean = seg.mean(axis=0)
    detr = seg - _drift(seg, revs)
    spec = np.fft.rfft(detr, axis=0)
    amp = 2.0 * np.abs(spec) / n
    freq = np.fft.rfftfreq(n, 1.0 / sample_rate)
    k = np.arange(freq.size)
    # bin k is spindle order k / revs
    tooth_bin = (k % (revs * flutes) == 0) & (k > 0)
    spindle_bin = (k % revs == 0) & (k > 0)
    forced = spindle_bin if spindle_forced else tooth_bin
    low = freq >= MIN_ORDER * spindle_freq
    free = (~forced) & low & (k > 0)
    ratio, chatter_f = 0.0, float("nan")
    for q in range(seg.shape[1]):
        a_tooth = float(amp[tooth_bin, q].max()) if tooth_bin.any() else 0.0
        if not free.any() or a_tooth <= 0:
            continue
        j = int(np.argmax(np.where(free, amp[:, q], -1.0)))
        r = float(amp[j, q]) / a_tooth
        if r > ratio:
            ratio, chatter_f = r, float(freq[j])
    harm = np.zeros((seg.shape[1], orders))
    top = min(orders, (freq.size - 1) // revs)
    harm[:, :top] = amp[revs: revs * top + 1: revs][:top].T
    off = (~spindle_bin) & low & (freq < NOISE_BAND * sample_rate) & (k > 0)
    if off.sum() >= 8:
        power = np.median(np.abs(spec[off]) ** 2, axis=0)
        noise = np.sqrt(power / (n * math.log(2.0)))
    else:
        noise = np.full(seg.shape[1], np.nan)
    chatter = ratio > threshold
    return CutFeatures(ratio=ratio, chatter=bool(chatter), chatter_freq=chatter_f if chatter else float("nan"),
                       peak_freq=chatter_f,
                       mean_force=mean, harmonics=harm, noise=noise, revolutions=revs)


#: an end revolution whose force swing is below half the typical one is idle or the cut's entry/exit
ENTRY_FRACTION = 0.5
#: ... and the engaged part starts (ends) where the swing reaches this fraction of the typical one
RAMPED = 0.95


def _engaged(x: np.ndarray, sample_rate: float, spindle_freq: float) -> tuple[int, int]:
    """Samples [start, stop) of the engaged cut: a record taken after a warm-up is engaged
    throughout; one with idle time or the cut's entry and exit at its ends loses those
    revolutions (judged by the force swing of each revolution, which an amplifier's offset and
    drift do not change)."""
    per_rev = sample_rate / spindle_freq
    revs = int(x.shape[0] // per_rev)
    if revs < 3:
        return 0, x.shape[0]
    edges = np.round(np.arange(revs + 1) * per_rev).astype(int)
    level = np.array([np.linalg.norm(x[edges[j]: edges[j + 1]].std(axis=0)) for j in range(revs)])
    typical = float(np.median(level))
    a, b = 0, revs
    if level[0] < ENTRY_FRACTION * typical:
        while a < revs // 2 and level[a] < RAMPED * typical:
            a += 1
    if level[-1] < ENTRY_FRACTION * typical:
        while b > a + revs // 2 and level[b - 1] < RAMPED * typical:
            b -= 1
    stop = x.shape[0] if b == revs else int(edges[b])
    return int(edges[a]), stop


def _drift(seg: np.ndarray, revs: int) -> np.ndarray:
    """Linear drift of each channel, from the means of its revolutions (a periodic part averages
    out over a revolution; a line fitted to the samples would take part of it) [N]."""
    n = seg.shape[0]
    t = np.arange(n) - 0.5 * (n - 1)
    if revs < 2:
        return np.zeros_like(seg)
    edges = np.linspace(0, n, revs + 1).round().astype(int)
    centres = np.array([0.5 * (edges[j] + edges[j + 1] - 1) for j in range(revs)]) - 0.5 * (n - 1)
    means = np.array([seg[edges[j]: edges[j + 1]].mean(axis=0) for j in range(revs)])
    slope = ((centres - centres.mean())[:, None] * (means - means.mean(axis=0))).sum(axis=0) / np.sum(
        (centres - centres.mean()) ** 2)
    # a linear trend leaks into every bin of a rectangular window: it is removed about the middle
    return t[:, None] * slope[None, :]
