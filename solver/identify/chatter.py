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
        to it (window main lobe plus speed uncertainty). Where the spindle harmonics lie closer
        than ``2 tolerance_bins + 1`` bins (few revolutions recorded), the bands would leave no bin
        free; the ratio is then read by :func:`spectrum_ratio` on whole revolutions.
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
    whole = x
    cut = int(trim * x.size)
    x = x[cut : x.size - cut] if x.size - 2 * cut >= 16 else x
    freq, amp = amplitude_spectrum(x, sample_rate)
    df = freq[1] - freq[0]
    lo = 0.5 * spindle_freq if min_freq is None else min_freq
    z = tooth_freq / spindle_freq
    if spindle_freq < (2 * tolerance_bins + 1) * df and abs(z - round(z)) < 1e-6 \
            and whole.size >= 2 * sample_rate / spindle_freq:
        # the bands around the forced harmonics would cover every bin (a short record at a low
        # speed): read the spectrum on whole revolutions at the end of the untrimmed record instead
        f = spectrum_ratio({"Fx_N": whole}, sample_rate, spindle_freq, int(round(z)),
                           sync_reference=None if spindle_freq == tooth_freq else np.inf, threshold=threshold)
        return ChatterIndicator(
            ratio=f.ratio, chatter=f.chatter, chatter_freq=f.chatter_freq,
            tooth_amplitude=f.tooth_amplitude, chatter_amplitude=float(f.ratio * f.tooth_amplitude),
            freq=f.freq, amplitude=f.amplitude["Fx_N"],
        )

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


# ------------------------------------------------------------------ criterion on whole revolutions
#: once-per-revolution content counts as chatter only this many times above the calibration cuts'
SYNC_EXCESS_FACTOR = 2.0
#: force channels the criterion reads, in this order
FORCE_CHANNELS = ("Fx_N", "Fy_N", "Fz_N")


@dataclass(frozen=True)
class SpectrumFeatures:
    """The ratio criterion and the harmonic content of one cut's force signals.

    Parameters
    ----------
    label : str
        ``"stable"`` or ``"chatter"`` (``ratio > threshold``).
    ratio : float
        The ratio the label is read from [-]: the largest counted amplitude off the tooth
        harmonics over the largest tooth-harmonic amplitude. Without a once-per-revolution
        reference every non-tooth bin counts (``max(ratio_async, ratio_sync)``); with one, the
        asynchronous bins count, and the spindle harmonics only where ``ratio_sync`` exceeds
        :data:`SYNC_EXCESS_FACTOR` times the reference.
    ratio_async : float
        Largest force-vector amplitude at a frequency that is no spindle harmonic, over the largest
        tooth-harmonic amplitude [-].
    ratio_sync : float
        Largest amplitude at a spindle harmonic that is no tooth harmonic, over the same [-].
    chatter_freq : float
        Frequency of the largest counted peak [Hz] (NaN when no bin counts).
    async_freq : float
        Frequency of the largest asynchronous peak [Hz].
    channel : str
        Channel with the larger share of the largest counted peak.
    revolutions : int
        Whole spindle revolutions analysed (the end of the record).
    samples : int
        Samples analysed per channel.
    rule : str
        ``"non-tooth"`` (every non-tooth bin counts) or ``"asynchronous"``.
    tooth_amplitude : float
        Largest tooth-harmonic amplitude of the force vector (root sum of squares of the
        channels' amplitudes) [N].
    mean_force : dict of str to float
        Mean of each force channel present (``Fz_N`` too) over the analysed revolutions [N]
        (offset included: without idle time an amplifier offset cannot be told from a mean force).
    tooth_harmonics : dict of str to ndarray
        Amplitudes of the tooth harmonics 1, 2, ... of each channel [N].
    spindle_harmonics : dict of str to ndarray
        Amplitudes of the spindle harmonics 1, 2, ... of each channel [N] (every ``flutes``-th
        is a tooth harmonic).
    freq : ndarray
        Frequencies of the spectrum bins [Hz].
    amplitude : dict of str to ndarray
        Single-sided amplitude spectrum of each channel [N].
    """

    label: str
    ratio: float
    ratio_async: float
    ratio_sync: float
    chatter_freq: float
    async_freq: float
    channel: str
    revolutions: int
    samples: int
    rule: str
    tooth_amplitude: float
    mean_force: dict[str, float]
    tooth_harmonics: dict[str, np.ndarray]
    spindle_harmonics: dict[str, np.ndarray]
    freq: np.ndarray
    amplitude: dict[str, np.ndarray]

    @property
    def chatter(self) -> bool:
        """Whether the cut is labelled chatter."""
        return self.label == "chatter"


def _whole_revolution_spectrum(x: np.ndarray, rev: float, revolutions: int) -> np.ndarray:
    """Amplitude spectrum of the last ``revolutions`` revolutions of ``x`` (rectangular window).

    The amplifier's linear drift is estimated from the means of successive revolutions, which a
    periodic force leaves unchanged (a straight-line fit to the samples would not: a periodic
    signal has a component along t), and subtracted before the transform.
    """
    m = int(round(revolutions * rev))
    seg = x[x.size - m:]
    t = np.arange(m, dtype=float)
    if revolutions >= 2:
        edges = np.round(np.arange(revolutions + 1) * rev).astype(int)
        edges[-1] = m
        means = np.array([seg[a:b].mean() for a, b in zip(edges[:-1], edges[1:])])
        centres = 0.5 * (edges[:-1] + edges[1:] - 1)
        slope = np.polyfit(centres, means, 1)[0]
        seg = seg - slope * (t - t.mean())
    spec = np.fft.rfft(seg)
    amp = 2.0 * np.abs(spec) / m
    amp[0] = abs(spec[0]) / m
    return amp


def spectrum_ratio(
    channels: dict[str, np.ndarray],
    sample_rate: float,
    spindle_freq: float,
    flutes: int,
    sync_reference: float | None = None,
    threshold: float = CHATTER_THRESHOLD,
) -> SpectrumFeatures:
    """The spectrum-ratio chatter criterion on a whole number of revolutions at the end of a record.

    Parameters
    ----------
    channels : dict of str to ndarray
        Recorded or simulated signals; the force channels ``Fx_N``, ``Fy_N`` (``Fz_N`` only
        when neither is present) are used [N]. Equal lengths.
    sample_rate : float
        [Hz].
    spindle_freq : float
        Spindle rotation frequency [Hz].
    flutes : int
        Teeth of the cutter (tooth-passing frequency ``flutes * spindle_freq``).
    sync_reference : float, optional
        Once-per-revolution ratio the campaign's shallow calibration cuts already show
        (:func:`sync_reference`); given, spindle harmonics count only well above it
        (``"asynchronous"`` rule). None: every non-tooth bin counts (``"non-tooth"`` rule).
    threshold : float
        Ratio above which the cut is chatter (:data:`CHATTER_THRESHOLD`).

    Returns
    -------
    SpectrumFeatures

    Raises
    ------
    InvalidInputError
        No force channel, non-finite samples, bad rates, or less than one revolution recorded.

    Notes
    -----
    The analysed length is the largest whole number ``N`` of revolutions the record holds, taken
    at its end (after the entry transient). With a rectangular window, bin ``k`` is at
    ``k / N`` times the spindle frequency: spindle harmonics are the bins ``k = jN`` and tooth
    harmonics ``k = jNz``, exactly, whatever ``N`` — at 600 rpm and 0.2 s (``N = 2``) the
    asynchronous content lies on the odd bins between the spindle harmonics. A forced periodic
    force puts nothing on the other bins, so no tolerance band around the harmonics is needed.
    Bins below half the spindle frequency (what remains of drift) are not counted.
    """
    used = [c for c in FORCE_CHANNELS[:2] if c in channels] or [c for c in FORCE_CHANNELS if c in channels]
    if not used:
        raise InvalidInputError("signals", sorted(channels), "a force channel Fx_N, Fy_N or Fz_N")
    if not sample_rate > 0:
        raise InvalidInputError("sample_rate", sample_rate, "> 0")
    if not spindle_freq > 0:
        raise InvalidInputError("spindle_freq", spindle_freq, "> 0")
    if int(flutes) != flutes or flutes < 1:
        raise InvalidInputError("flutes", flutes, "an integer >= 1")
    flutes = int(flutes)
    xs = [np.asarray(channels[c], dtype=float) for c in used]
    n = xs[0].size
    for c, x in zip(used, xs):
        if x.ndim != 1 or x.size != n:
            raise InvalidInputError(f"signals.{c}", x.shape, f"a 1-D signal of {n} samples like {used[0]}")
        if not np.all(np.isfinite(x)):
            raise InvalidInputError(f"signals.{c}", "non-finite samples", "finite numbers")
    rev = sample_rate / spindle_freq
    revolutions = int(np.floor(n / rev + 1e-9))
    if revolutions < 1 or rev < 4:
        raise InvalidInputError(
            "signals", f"{n} samples ({n / sample_rate:.4g} s)",
            f"at least one spindle revolution of {1 / spindle_freq:.4g} s sampled at >= 4 points",
        )
    N = revolutions
    amps = {c: _whole_revolution_spectrum(x, rev, N) for c, x in zip(used, xs)}
    m = int(round(N * rev))
    freq = np.arange(m // 2 + 1) * sample_rate / m
    k = np.arange(freq.size)
    spindle_bin = (k % N == 0) & (k > 0)
    tooth_bin = (k % (N * flutes) == 0) & (k > 0)
    counted = k >= 0.5 * N
    async_bin = counted & ~spindle_bin
    sync_bin = counted & spindle_bin & ~tooth_bin

    # the force vector's amplitude at each frequency, whatever its direction in the plane
    total = np.sqrt(sum(a**2 for a in amps.values()))
    tooth_amp = float(total[tooth_bin].max()) if tooth_bin.any() else 0.0

    def largest(mask):
        if not mask.any():
            return 0.0, float("nan"), used[0]
        j = int(np.argmax(np.where(mask, total, -1.0)))
        ch = max(used, key=lambda c: amps[c][j])
        return float(total[j]), float(freq[j]), ch

    a_async, f_async, ch_async = largest(async_bin)
    a_sync, f_sync, ch_sync = largest(sync_bin)

    def over(a):
        return a / tooth_amp if tooth_amp > 0 else (np.inf if a > 0 else 0.0)

    r_async, r_sync = over(a_async), over(a_sync)
    if sync_reference is None:
        rule = "non-tooth"
        count_sync = True
    else:
        rule = "asynchronous"
        count_sync = r_sync > SYNC_EXCESS_FACTOR * sync_reference
    if count_sync and r_sync > r_async:
        ratio, f_chat, ch = r_sync, f_sync, ch_sync
    else:
        ratio, f_chat, ch = r_async, f_async, ch_async
    # mean forces of every force channel (Fz too: it carries K_a), over the same revolutions
    seg_means = {c: float(np.mean(np.asarray(channels[c], dtype=float)[-m:]))
                 for c in FORCE_CHANNELS if c in channels and np.size(channels[c]) == n}
    nt = (freq.size - 1) // (N * flutes)
    ns = (freq.size - 1) // N
    return SpectrumFeatures(
        label="chatter" if ratio > threshold else "stable",
        ratio=float(ratio),
        ratio_async=float(r_async),
        ratio_sync=float(r_sync),
        chatter_freq=f_chat if ratio > 0 else float("nan"),
        async_freq=f_async,
        channel=ch,
        revolutions=N,
        samples=m,
        rule=rule,
        tooth_amplitude=tooth_amp,
        mean_force=seg_means,
        tooth_harmonics={c: a[N * flutes * np.arange(1, nt + 1)] for c, a in amps.items()},
        spindle_harmonics={c: a[N * np.arange(1, ns + 1)] for c, a in amps.items()},
        freq=freq,
        amplitude=amps,
    )


def sync_reference(calibration: list[SpectrumFeatures], threshold: float = CHATTER_THRESHOLD) -> float | None:
    """Once-per-revolution ratio that shallow calibration cuts already show, if they show one.

    Parameters
    ----------
    calibration : list of SpectrumFeatures
        Features of the campaign's shallow calibration cuts (:func:`spectrum_ratio` without a
        reference).
    threshold : float
        The criterion's threshold.

    Returns
    -------
    float or None
        The largest ``ratio_sync`` of the calibration cuts free of asynchronous content when their
        median exceeds ``threshold`` (runout or uneven pitch make spindle harmonics part of every
        stable cut, and a shop then labels by asynchronous content); None otherwise (every
        non-tooth bin counts).
    """
    quiet = [f.ratio_sync for f in calibration if f.ratio_async <= threshold and np.isfinite(f.ratio_sync)]
    if not quiet or float(np.median(quiet)) <= threshold:
        return None
    return float(max(quiet))
