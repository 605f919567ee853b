"""Stable/chatter classification of recorded cuts with the seed paper's ratio criterion.

The criterion (seed paper section 2.3.2, after Sims) is :func:`~.chatter.chatter_ratio`. On a real
recording it needs care: the spectrum is taken only over the steady engaged window (tool entry and
exit transients and the idle time around the cut removed, :mod:`.windows`), with the amplifier's
offset and drift subtracted, over a whole number of spindle revolutions so that the forced
harmonics fall on bins. Several force channels are combined: the largest non-forced amplitude of
any channel over the largest tooth-harmonic amplitude of any channel, so a cut that chatters in
one direction only is not missed and a channel with little force cannot raise a false alarm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from .chatter import CHATTER_THRESHOLD, chatter_ratio
from .windows import remove_baseline, steady_window

FORCE_CHANNELS = ("Fx_N", "Fy_N", "Fz_N")


@dataclass(frozen=True)
class CutClassification:
    """Classification of one recorded cut.

    Parameters
    ----------
    label : str
        ``"stable"`` or ``"chatter"``.
    ratio : float
        Largest non-forced over largest tooth-harmonic amplitude [-].
    chatter_freq : float
        Frequency of the largest non-forced peak [Hz] (NaN if none).
    channel : str
        Channel holding that peak.
    window : tuple of int
        Steady window used ``(start, stop)`` [samples].
    freq : ndarray
        Frequencies of the spectra [Hz].
    amplitude : dict of str to ndarray
        Amplitude spectrum of each channel used [N].
    """

    label: str
    ratio: float
    chatter_freq: float
    channel: str
    window: tuple[int, int]
    freq: np.ndarray
    amplitude: dict[str, np.ndarray]


@dataclass(frozen=True)
class Agreement:
    """Classified labels against recorded ones.

    Parameters
    ----------
    table : dict of str to dict of str to int
        ``table[recorded][classified]`` counts, recorded in ``"stable"``, ``"chatter"``, ``"unknown"``.
    agree : int
        Cuts with a recorded label equal to the classified one.
    labelled : int
        Cuts with a recorded label.
    """

    table: dict[str, dict[str, int]]
    agree: int
    labelled: int

    @property
    def rate(self) -> float:
        """Fraction of labelled cuts that agree (NaN without labelled cuts) [-]."""
        return self.agree / self.labelled if self.labelled else float("nan")


def classify_recording(
    channels: dict[str, np.ndarray],
    sample_rate: float,
    spindle_freq: float,
    flutes: int,
    threshold: float = CHATTER_THRESHOLD,
    uniform_pitch: bool = True,
) -> CutClassification:
    """Classify one recorded cut.

    Parameters
    ----------
    channels : dict of str to ndarray
        Recorded channels; ``Fx_N``, ``Fy_N`` (and ``Fz_N``) are used [N].
    sample_rate : float
        [Hz].
    spindle_freq : float
        Spindle rotation frequency [Hz].
    flutes : int
        Number of flutes (tooth-passing frequency = flutes * spindle_freq).
    threshold : float
        Ratio above which the cut is chatter (seed paper: 0.10).
    uniform_pitch : bool
        With uneven pitch (or runout) every spindle harmonic is forced.

    Returns
    -------
    CutClassification
    """
    used = [c for c in FORCE_CHANNELS[:2] if c in channels] or [c for c in FORCE_CHANNELS if c in channels]
    if not used:
        raise InvalidInputError("signals", sorted(channels), "a force channel Fx_N, Fy_N or Fz_N")
    if not (spindle_freq > 0 and sample_rate > 0 and flutes >= 1):
        raise InvalidInputError("spindle_freq", spindle_freq, "> 0 with sample_rate > 0 and flutes >= 1")
    xs = [np.asarray(channels[c], dtype=float) for c in used]
    win = steady_window(xs, sample_rate, spindle_freq)
    tooth = flutes * spindle_freq
    best_tooth, best_chat, best_f, best_ch = 0.0, 0.0, float("nan"), used[0]
    amps, freq = {}, np.zeros(0)
    for name, x in zip(used, xs):
        seg = remove_baseline(x, win)[win.start: win.stop]
        if seg.size < 16:
            raise InvalidInputError("signals", f"{seg.size} steady samples", "a recording of at least 16 samples")
        ind = chatter_ratio(seg, sample_rate, tooth, spindle_freq=spindle_freq if not uniform_pitch else tooth,
                            threshold=threshold, trim=0.0)
        amps[name] = ind.amplitude
        freq = ind.freq
        best_tooth = max(best_tooth, ind.tooth_amplitude)
        if ind.chatter_amplitude > best_chat:
            best_chat, best_f, best_ch = ind.chatter_amplitude, ind.chatter_freq, name
    ratio = best_chat / best_tooth if best_tooth > 0 else (np.inf if best_chat > 0 else 0.0)
    return CutClassification(
        label="chatter" if ratio > threshold else "stable",
        ratio=float(ratio),
        chatter_freq=float(best_f),
        channel=best_ch,
        window=(win.start, win.stop),
        freq=freq,
        amplitude=amps,
    )


def agreement(recorded: list[str | None], classified: list[str]) -> Agreement:
    """Agreement table of classified against recorded labels (None = unknown)."""
    if len(recorded) != len(classified):
        raise InvalidInputError("classified", len(classified), f"{len(recorded)} labels, one per recorded label")
    table = {r: {c: 0 for c in ("stable", "chatter")} for r in ("stable", "chatter", "unknown")}
    agree = labelled = 0
    for r, c in zip(recorded, classified):
        table[r or "unknown"][c] += 1
        if r is not None:
            labelled += 1
            agree += int(r == c)
    return Agreement(table=table, agree=agree, labelled=labelled)
