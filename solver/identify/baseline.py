"""The zero of a dynamometer's force channels, from the part of each tooth period where no tooth cuts.

A dynamometer's amplifier adds an offset and a slow drift to every channel; a campaign recorded
without an idle segment before or after the cut gives no direct zero. Where the teeth leave a gap
between their passes (the engaged arc plus the helix lag shorter than the tooth pitch) the cutting
force there is exactly zero, whatever the coefficients and the vibration of a stable cut: the
recording in that gap is the channel's offset and drift plus noise. The gap is found by matching the
tooth-synchronous average of the recording with the rigid force law's waveform (its phase in the
record is unknown); a line fitted to the gap's samples is the channel's baseline over the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .. import spec
from ..io.campaign import CampaignData
from .coefficients import rigid_cut_forces

#: smallest gap between tooth passes, as a fraction of the tooth period, for a baseline [-]
MIN_GAP = 0.08
#: part of the gap left out at each of its ends (the waveform's phase is known to a few bins) [-]
GAP_MARGIN = 0.25
#: bins of the tooth-synchronous average, at most (fewer where the samples fall on fewer phases)
BINS = 256
#: ... and at least
MIN_BINS = 32
#: smallest share of the average's variance the rigid waveform must explain to trust its phase [-]
MIN_MATCH = 0.5
#: axial slices of the rigid waveform with a helix
SLICES = 16
#: largest structure left in the gap, as a fraction of the force swing over a tooth period (the
#: offset's bias is of the structure's size; noise averages out) [-]
MAX_GAP_STRUCTURE = 0.05
#: force channels whose baseline is estimated
CHANNELS = ("Fx_N", "Fy_N")


@dataclass(frozen=True)
class Baseline:
    """Baseline of the force channels of one recording: ``offset + slope * (t - t_mid)`` [N, N/s],
    ``t_mid`` the record's middle, from ``samples`` samples in the gaps between tooth passes."""

    offset: dict[str, float]
    slope: dict[str, float]
    samples: int
    gap: float  # gap between tooth passes, fraction of the tooth period

    def values(self, n: int, sample_rate: float) -> np.ndarray:
        """The baseline at the ``n`` samples of the record, one column per channel (n, 2) [N]."""
        return np.column_stack([self.offset[c] + self.slope[c] * _centred_time(n, sample_rate) for c in CHANNELS])


def _centred_time(n: int, sample_rate: float) -> np.ndarray:
    """Times of ``n`` samples about the record's middle [s]."""
    return (np.arange(n) - 0.5 * (n - 1)) / sample_rate


def gap_fraction(flutes: int, entry: float, exit_: float, helix_lag: float) -> float:
    """Fraction of the tooth period in which no tooth cuts (negative: the passes overlap)."""
    pitch = 2 * math.pi / flutes
    return (pitch - (exit_ - entry) - helix_lag) / pitch


def tooth_waveform(spindle_freq: float, flutes: int, axial_depth: float, feed: float, entry: float, exit_: float,
                   helix_lag: float, coefficients: np.ndarray, bins: int = BINS) -> np.ndarray:
    """Rigid force law's Fx, Fy over one tooth period, ``bins`` points, the helix by axial slices (2, bins)."""
    tooth_period = 1.0 / (flutes * spindle_freq)
    t = (np.arange(bins) + 0.5) / bins * tooth_period
    out = np.zeros((3, bins))
    for z in (np.arange(SLICES) + 0.5) / SLICES:
        # a slice at height z lags by z * helix_lag: it reaches an angle later
        out += rigid_cut_forces(t - z * helix_lag / (2 * math.pi * spindle_freq), spindle_freq, flutes,
                                axial_depth / SLICES, feed, entry, exit_, coefficients)
    return out[:2]


def estimate_baseline(forces: np.ndarray, sample_rate: float, spindle_freq: float, flutes: int,
                      axial_depth: float, feed: float, entry: float, exit_: float, helix_lag: float,
                      coefficients: np.ndarray) -> Baseline | None:
    """Baseline of a recording's force channels, or None where the teeth leave no gap or the
    recording does not look like the rigid waveform (chatter, another geometry).

    Parameters
    ----------
    forces : ndarray, shape (n, 2)
        Fx, Fy as recorded [N].
    sample_rate, spindle_freq : float
        [Hz].
    flutes : int
    axial_depth, feed : float
        [m].
    entry, exit_ : float
        Immersion angles [rad].
    helix_lag : float
        Angle by which the helix delays the top of the cut behind its bottom, 2 a tan(beta) / D [rad].
    coefficients : ndarray, shape (6,)
        Cutting coefficients of the waveform's shape (nominal values do) [N/m², N/m].

    Returns
    -------
    Baseline or None
    """
    x = np.asarray(forces, dtype=float)
    n = x.shape[0]
    g = gap_fraction(flutes, entry, exit_, helix_lag)
    tooth_freq = flutes * spindle_freq
    if g < MIN_GAP or n < 4 * BINS or not np.all(np.isfinite(x)) or n * tooth_freq / sample_rate < 2:
        return None
    phase = np.mod(np.arange(n) / sample_rate * tooth_freq, 1.0)
    found = _phase_bins(phase)
    if found is None:
        return None
    b, bins = found
    count = np.bincount(b, minlength=bins)
    avg = np.stack([np.bincount(b, x[:, q], minlength=bins) / count for q in range(2)])
    wave = tooth_waveform(spindle_freq, flutes, axial_depth, feed, entry, exit_, helix_lag, coefficients, bins)
    a0 = avg - avg.mean(axis=1, keepdims=True)
    w0 = wave - wave.mean(axis=1, keepdims=True)
    # circular cross-correlation of the average with the waveform shifted by s bins, both channels
    corr = np.real(np.fft.ifft(np.sum(np.fft.fft(a0, axis=1) * np.conj(np.fft.fft(w0, axis=1)), axis=0)))
    s = int(np.argmax(corr))
    ww, aa = float(np.sum(w0**2)), float(np.sum(a0**2))
    if ww <= 0 or aa <= 0 or corr[s] <= 0 or corr[s] ** 2 / (ww * aa) < MIN_MATCH:
        return None
    shifted = np.roll(wave, s, axis=1)
    zero = np.all(np.abs(shifted) <= 1e-9 * float(np.max(np.abs(wave))), axis=0)
    keep = zero.copy()
    for k in range(1, max(1, int(math.ceil(GAP_MARGIN * g * bins))) + 1):
        keep &= np.roll(zero, k) & np.roll(zero, -k)
    sel = keep[b]
    if sel.sum() < 32:
        return None
    X = np.column_stack([np.ones(int(sel.sum())), _centred_time(n, sample_rate)[sel]])
    coef, *_ = np.linalg.lstsq(X, x[sel], rcond=None)
    swing = float(np.linalg.norm(avg.max(axis=1) - avg.min(axis=1)))
    if not _flat(x[sel] - X @ coef, b[sel], swing):
        return None
    return Baseline(offset={c: float(coef[0, q]) for q, c in enumerate(CHANNELS)},
                    slope={c: float(coef[1, q]) for q, c in enumerate(CHANNELS)},
                    samples=int(sel.sum()), gap=float(g))


def _phase_bins(phase: np.ndarray) -> tuple[np.ndarray, int] | None:
    """Bin of each sample's phase in the tooth period [0, 1) and the number of bins: :data:`BINS`,
    halved while a bin stays empty (down to :data:`MIN_BINS`; None below). Where the tooth period
    is a ratio of small whole numbers of samples (24000 rpm with three flutes at 50 kHz: 125
    samples in three periods), the samples fall on that many phases only."""
    bins = BINS
    while bins >= MIN_BINS:
        b = np.minimum((phase * bins).astype(int), bins - 1)
        if np.all(np.bincount(b, minlength=bins) > 0):
            return b, bins
        bins //= 2
    return None


def _flat(residual: np.ndarray, bins: np.ndarray, swing: float) -> bool:
    """Whether the gap's samples, about their baseline, average to zero over the tooth period:
    the root-mean-square of their bin means (less what the noise puts there) at most
    :data:`MAX_GAP_STRUCTURE` of the recording's force swing. A sensor's resonance ringing into
    the gap after each tooth pass, or a tooth that still cuts there, fails."""
    used, idx = np.unique(bins, return_inverse=True)
    n_b = np.bincount(idx)
    for q in range(residual.shape[1]):
        r = residual[:, q]
        means = np.bincount(idx, r) / n_b
        structure = max(float(np.mean(means**2 - np.var(r) / n_b)), 0.0)
        if math.sqrt(structure) > MAX_GAP_STRUCTURE * swing:
            return False
    return True


def remove_baselines(data: CampaignData, notes: list[str]) -> CampaignData:
    """The campaign with each recording's force baseline subtracted where the teeth leave a gap
    (:func:`estimate_baseline`); a note says on how many cuts and how large the offsets were."""
    c = data.campaign
    if c.model is None or not data.recordings:
        return data
    tool = c.model.system.tool
    if tool.pitch_angles_deg is not None and len(set(tool.pitch_angles_deg)) > 1:
        notes.append("force baselines: not estimated (an uneven pitch: the gaps between tooth passes differ)")
        return data
    cut_k = c.model.system.cutting
    K = np.array([cut_k.kt_n_per_mm2 * 1e6, cut_k.kr_n_per_mm2 * 1e6, 0.0,
                  (cut_k.kte_n_per_mm or 0.0) * 1e3, (cut_k.kre_n_per_mm or 0.0) * 1e3, 0.0])
    D = tool.diameter_mm * 1e-3
    recordings = dict(data.recordings)
    offsets, tried, removed = [], 0, 0
    for cut in c.cuts:
        rec = data.recordings.get(cut.id)
        op = c.operation_of(cut)
        if rec is None or op is None or not all(ch in rec.channels for ch in CHANNELS):
            continue
        tried += 1
        geo = spec.operation_to_si(op)
        entry, exit_ = geo.immersion_angles(D)
        depth = cut.axial_depth_mm * 1e-3
        lag = 2 * depth * math.tan(math.radians(tool.helix_angle_deg)) / D
        forces = np.column_stack([np.asarray(rec.channels[ch], dtype=float) for ch in CHANNELS])
        base = estimate_baseline(forces, rec.sample_rate, cut.spindle_speed_rpm / 60.0, tool.flutes, depth,
                                 geo.feed_per_tooth, entry, exit_, lag, K)
        if base is None:
            continue
        corrected = forces - base.values(forces.shape[0], rec.sample_rate)
        channels = dict(rec.channels)
        channels.update({ch: corrected[:, q] for q, ch in enumerate(CHANNELS)})
        recordings[cut.id] = replace(rec, channels=channels, zero_offsets=dict(base.offset))
        offsets.extend(abs(v) for v in base.offset.values())
        removed += 1
    if tried:
        if removed:
            notes.append(f"force baselines: offset and drift of Fx, Fy removed on {removed} of {tried} "
                         f"recorded cuts, from the samples between tooth passes (median offset "
                         f"{float(np.median(offsets)):.2f} N)")
        else:
            notes.append(f"force baselines: not estimated (no gap between tooth passes, or no recording "
                         f"like the rigid waveform, on any of {tried} recorded cuts)")
    return replace(data, recordings=recordings)
