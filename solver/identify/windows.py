"""The steady part of a recorded cut: where the tool is engaged, away from entry and exit.

A recording usually starts and ends with the tool out of the material (only the amplifier's offset
and drift), and has transients while the cutter enters and leaves. Both would bias a mean force and
smear a spectrum, so identification works on the steady window found here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError


@dataclass(frozen=True)
class SteadyWindow:
    """Sample range of the steady cut and the idle baseline around it.

    Parameters
    ----------
    start, stop : int
        Steady window ``[start, stop)``, a whole number of spindle revolutions [samples].
    engaged_start, engaged_stop : int
        The whole engaged part, transients included [samples].
    revolutions : int
        Whole revolutions in the steady window.
    idle : ndarray of bool
        Samples where the tool is out of the material (usable as a baseline).
    """

    start: int
    stop: int
    engaged_start: int
    engaged_stop: int
    revolutions: int
    idle: np.ndarray


def steady_window(
    channels: list[np.ndarray], sample_rate: float, spindle_freq: float, transient_fraction: float = 0.1
) -> SteadyWindow:
    """Find the steady engaged window of a recording.

    Parameters
    ----------
    channels : list of ndarray
        Force channels of equal length [N].
    sample_rate : float
        [Hz].
    spindle_freq : float
        Spindle rotation frequency [Hz].
    transient_fraction : float
        Fraction of the engaged part dropped at each end, beyond one revolution (entry/exit) [-].

    Returns
    -------
    SteadyWindow

    Notes
    -----
    Engagement is judged per spindle revolution from the peak-to-peak value of each channel: an
    amplifier's slow drift barely changes within one revolution, while cutting makes the force
    swing by a large fraction of its peak every tooth pass. Gaps of up to three revolutions (or 5 %
    of the record) between engaged revolutions are bridged: a chattering tool leaves the material
    for whole revolutions while the cut goes on.
    """
    if not channels:
        raise InvalidInputError("channels", "[]", "at least one force channel")
    n = channels[0].size
    if not (sample_rate > 0 and spindle_freq > 0):
        raise InvalidInputError("spindle_freq", spindle_freq, "> 0")
    rev = sample_rate / spindle_freq
    nrev = int(n // rev)
    if nrev < 2:
        return SteadyWindow(0, n, 0, n, max(nrev, 0), np.zeros(n, dtype=bool))
    edges = np.round(np.arange(nrev + 1) * rev).astype(int)
    p2p = np.zeros(nrev)
    for x in channels:
        x = np.asarray(x, dtype=float)
        p2p += np.array([np.ptp(x[edges[i]: edges[i + 1]]) for i in range(nrev)])
    top = np.sort(p2p)[nrev // 2:]
    ref = float(np.median(top))
    engaged = p2p >= 0.3 * ref
    # in heavy chatter the tool jumps out of the cut for a revolution or two at a time; those
    # short gaps between engaged revolutions belong to the cut, unlike the idle time at its ends
    bridge = max(3, int(0.05 * nrev))
    on = np.flatnonzero(engaged)
    for a, b in zip(on[:-1], on[1:]):
        if 1 < b - a <= bridge + 1:
            engaged[a:b] = True
    # longest run of engaged revolutions
    best, cur, best_end = 0, 0, 0
    for i, e in enumerate(engaged):
        cur = cur + 1 if e else 0
        if cur > best:
            best, best_end = cur, i + 1
    first, last = best_end - best, best_end
    drop = 1 + int(transient_fraction * best)
    s, e = first + drop, last - drop
    if e - s < 2:
        s, e = first, last
    idle = np.zeros(n, dtype=bool)
    idle_rev = ~engaged
    # only revolutions clearly outside the engaged run count as baseline (not the ramp next to it)
    for i in range(nrev):
        if idle_rev[i] and (i < first - 1 or i > last):
            idle[edges[i]: edges[i + 1]] = True
    return SteadyWindow(int(edges[s]), int(edges[e]), int(edges[first]), int(edges[last]), int(e - s), idle)


def remove_baseline(x: np.ndarray, window: SteadyWindow) -> np.ndarray:
    """Subtract the amplifier's offset and linear drift, fitted on the idle samples.

    With idle samples before and after the cut the drift line is interpolated through it; with
    idle samples on one side only the offset alone is removed; without any, ``x`` is returned.
    """
    x = np.asarray(x, dtype=float)
    idx = np.flatnonzero(window.idle)
    if idx.size < 4:
        return x
    t = np.arange(x.size, dtype=float)
    if np.any(idx < window.engaged_start) and np.any(idx >= window.engaged_stop):
        a, b = np.polyfit(t[idx], x[idx], 1)
        return x - (a * t + b)
    return x - float(np.mean(x[idx]))


def engaged_channels(channels: dict[str, np.ndarray], sample_rate: float, spindle_freq: float,
                     names: tuple[str, ...] = ("Fx_N", "Fy_N", "Fz_N")) -> dict[str, np.ndarray]:
    """The force channels as the cut saw them: without idle time around it, when the record has any.

    Parameters
    ----------
    channels : dict of str to ndarray
        Recorded channels [N].
    sample_rate, spindle_freq : float
        [Hz].
    names : tuple of str
        Channels to return (those present).

    Returns
    -------
    dict of str to ndarray
        Where the record holds idle revolutions (tool out of the material), each channel's steady
        window (:func:`steady_window`) with the offset and drift fitted on the idle samples
        removed (:func:`remove_baseline`); otherwise the channels unchanged (a record of the cut
        alone, as a dynamometer recorded after the entry, is analysed whole). The samples kept
        are ``engaged_range(...)`` of the record.
    """
    out, _ = _engaged(channels, sample_rate, spindle_freq, names)
    return out


def engaged_range(channels: dict[str, np.ndarray], sample_rate: float, spindle_freq: float,
                  names: tuple[str, ...] = ("Fx_N", "Fy_N", "Fz_N")) -> tuple[int, int]:
    """Sample range ``[start, stop)`` of the record that :func:`engaged_channels` keeps."""
    _, rng = _engaged(channels, sample_rate, spindle_freq, names)
    return rng


def _engaged(channels, sample_rate, spindle_freq, names):
    used = [c for c in names if c in channels]
    xs = [np.asarray(channels[c], dtype=float) for c in used]
    if not xs:
        return {}, (0, 0)
    win = steady_window(xs, sample_rate, spindle_freq)
    if win.idle.sum() < 4:
        return dict(zip(used, xs)), (0, xs[0].size)
    return {c: remove_baseline(x, win)[win.start: win.stop] for c, x in zip(used, xs)}, (win.start, win.stop)
