"""Stable/chatter classification of recorded cuts with the seed paper's ratio criterion.

The criterion (seed paper section 2.3.2, after Sims) is :func:`~.chatter.spectrum_ratio`: the
spectrum over a whole number of spindle revolutions at the end of the cut, so that the forced
harmonics fall on bins. A record with idle time around the cut is first cut to its steady engaged
window, with the amplifier's offset and drift fitted on the idle samples subtracted
(:func:`~.windows.engaged_channels`). The force channels are combined into the force vector's
amplitude at each frequency, so a cut that chatters in one direction only is not missed and a
channel with little force cannot raise a false alarm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from .chatter import CHATTER_THRESHOLD, FORCE_CHANNELS, spectrum_ratio
from .windows import engaged_channels, engaged_range

__all__ = ["FORCE_CHANNELS", "Agreement", "CutClassification", "agreement", "classify_recording"]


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
        Samples of the record analysed ``(start, stop)``.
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
    if not (spindle_freq > 0 and sample_rate > 0 and flutes >= 1):
        raise InvalidInputError("spindle_freq", spindle_freq, "> 0 with sample_rate > 0 and flutes >= 1")
    engaged = engaged_channels(channels, sample_rate, spindle_freq)
    _, stop = engaged_range(channels, sample_rate, spindle_freq)
    if not engaged:
        raise InvalidInputError("signals", sorted(channels), "a force channel Fx_N, Fy_N or Fz_N")
    # with uneven pitch or runout every spindle harmonic is forced: count asynchronous content only
    f = spectrum_ratio(engaged, sample_rate, spindle_freq, flutes,
                       sync_reference=None if uniform_pitch else np.inf, threshold=threshold)
    return CutClassification(
        label=f.label,
        ratio=f.ratio,
        chatter_freq=f.chatter_freq,
        channel=f.channel,
        window=(stop - f.samples, stop),
        freq=f.freq,
        amplitude=f.amplitude,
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
