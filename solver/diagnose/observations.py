"""What each cut of a campaign shows: its observed label, chatter frequency and mean forces.

The observed label of a cut with force signals is the one the seed paper's ratio criterion gives
its spectrum (:func:`~solver.identify.classify.classify_recording`, section 2.3.2): the
signals are the measurement, the recorded label a note. A cut without signals keeps its
recorded label and recorded chatter frequency (a stability chart read off a paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import spec
from ..errors import InvalidInputError
from ..io.campaign import CampaignData
from ..identify.classify import classify_recording
from ..identify.windows import remove_baseline, steady_window

#: name of the workpiece variant of cuts that name none
DEFAULT_VARIANT = "(default)"
#: highest frequency of the tooth harmonics kept for the sensor check [Hz] (a dynamometer's
#: resonance lies in the low kHz, the Kistler 9257A's near 2-3 kHz with a workpiece on it)
SPECTRUM_MAX = 8000.0
MAX_TOOTH_ORDERS = 40


def tooth_orders(tooth: float, sample_rate: float) -> int:
    """Tooth orders kept: up to SPECTRUM_MAX and 30 % of the sample rate (below the acquisition
    filter's roll-off), at most MAX_TOOTH_ORDERS."""
    return int(min(MAX_TOOTH_ORDERS, min(SPECTRUM_MAX, 0.3 * sample_rate) // tooth))


@dataclass(frozen=True)
class CutObservation:
    """One cut, in SI, with what was observed.

    Parameters
    ----------
    id : str
    index : int
        Position in the campaign's cut list.
    spindle_speed : float
        [rad/s].
    rpm : float
        Spindle speed [rpm] (kept for messages and grouping).
    depth : float
        Axial depth [m].
    operation : spec.Operation
        The cut's complete operation (default operation with the cut's overrides).
    variant : str
        Workpiece variant.
    label : str or None
        ``"stable"``, ``"chatter"`` or None (unknown).
    chatter_freq : float
        Observed chatter frequency [Hz]; NaN if none.
    mean_force : ndarray, shape (3,)
        Mean workpiece force over the steady window [N]; NaN without signals or for chatter cuts.
    recorded_label : str or None
        The label written in ``campaign.json``.
    sims_ratio : float
        Ratio criterion of the signals [-]; NaN without signals.
    harmonics : ndarray, shape (2, K) or None
        Amplitudes of Fx, Fy at spindle orders 1..K (K = 2 flutes) over the steady window [N];
        stable cuts with signals of a multi-flute cutter only.
    tooth_harmonics : ndarray, shape (2, M) or None
        Amplitudes of Fx, Fy at the tooth orders (k flutes, k = 1..M, up to :data:`SPECTRUM_MAX`
        and 30 % of the sample rate) over the steady window [N]; stable cuts with signals.
    runout_peaks : bool
        The ratio criterion with only tooth harmonics forced called the cut chatter at a spindle
        harmonic, and the cut is stable once spindle harmonics count as forced (runout's
        signature, not chatter).
    """

    id: str
    index: int
    spindle_speed: float
    rpm: float
    depth: float
    operation: spec.Operation
    variant: str
    label: str | None
    chatter_freq: float
    mean_force: np.ndarray
    recorded_label: str | None
    sims_ratio: float
    harmonics: np.ndarray | None = None
    runout_peaks: bool = False
    tooth_harmonics: np.ndarray | None = None

    @property
    def has_force(self) -> bool:
        return bool(np.all(np.isfinite(self.mean_force[:2])))

    @property
    def condition(self) -> tuple:
        """Key of the stability boundary the cut lies on: variant, a_e, milling, temperature."""
        op = self.operation
        return (self.variant, op.radial_depth_mm, op.milling, op.workpiece_temperature_degc)


def observe(data: CampaignData, notes: list[str]) -> list[CutObservation]:
    """Observations of every cut of ``data`` that has a complete operation.

    Parameters
    ----------
    data : CampaignData
        The campaign; it must carry a nominal model (the flutes give the tooth frequency).
    notes : list of str
        Appended with why a cut was left out or its signals not used.

    Returns
    -------
    list of CutObservation
    """
    c = data.campaign
    if c.model is None:
        raise InvalidInputError("model", None, "a nominal model (system + operation) to diagnose against")
    tool = c.model.system.tool
    uniform = tool.pitch_angles_deg is None and tool.runout_um == 0
    out: list[CutObservation] = []
    for i, cut in enumerate(c.cuts):
        op = c.operation_of(cut)
        if op is None:
            notes.append(f"cut {cut.id}: no complete operation, left out")
            continue
        label, freq, ratio = cut.label, float(cut.chatter_frequency_hz or np.nan), float("nan")
        force = np.full(3, np.nan)
        harmonics, runout_peaks, tooth_h = None, False, None
        rec = data.recordings.get(cut.id)
        if rec is not None:
            spindle = cut.spindle_speed_rpm / 60.0
            try:
                cls = classify_recording(rec.channels, rec.sample_rate, spindle, tool.flutes, uniform_pitch=uniform)
            except InvalidInputError as exc:
                notes.append(f"cut {cut.id}: signals not used ({exc})")
            else:
                if cls.label == "chatter" and uniform and tool.flutes > 1 and _at_spindle_harmonic(
                        cls.chatter_freq, spindle, rec.sample_rate, cls.window):
                    # a peak at a spindle harmonic of an evenly pitched cutter: runout forces it;
                    # judge chatter with every spindle harmonic forced
                    alt = classify_recording(rec.channels, rec.sample_rate, spindle, tool.flutes,
                                             uniform_pitch=False)
                    if alt.label == "stable":
                        cls, runout_peaks = alt, True
                label, ratio = cls.label, float(cls.ratio)
                freq = float(cls.chatter_freq) if cls.label == "chatter" else float("nan")
                if cls.label == "stable":
                    force = _mean_force(rec, spindle)
                    if tool.flutes > 1:
                        harmonics = spindle_harmonics(rec, spindle, 2 * tool.flutes)
                    m = tooth_orders(spindle * tool.flutes, rec.sample_rate)
                    if m >= 2:
                        allh = spindle_harmonics(rec, spindle, m * tool.flutes)
                        tooth_h = None if allh is None else allh[:, tool.flutes - 1:: tool.flutes]
        out.append(CutObservation(
            id=cut.id, index=i, spindle_speed=cut.spindle_speed_rpm * 2 * np.pi / 60.0,
            rpm=float(cut.spindle_speed_rpm), depth=cut.axial_depth_mm * 1e-3, operation=op,
            variant=cut.workpiece or DEFAULT_VARIANT, label=label, chatter_freq=freq,
            mean_force=force, recorded_label=cut.label, sims_ratio=ratio, harmonics=harmonics,
            runout_peaks=runout_peaks, tooth_harmonics=tooth_h,
        ))
    return out


def _mean_force(rec, spindle: float) -> np.ndarray:
    """Mean of each force channel over the steady window, baseline (offset, drift) removed [N]."""
    names = ("Fx_N", "Fy_N", "Fz_N")
    present = [n for n in names if n in rec.channels]
    force = np.full(3, np.nan)
    if not present:
        return force
    xs = [np.asarray(rec.channels[n], dtype=float) for n in present]
    win = steady_window(xs, rec.sample_rate, spindle)
    for n, x in zip(present, xs):
        force[names.index(n)] = float(np.mean(remove_baseline(x, win)[win.start: win.stop]))
    return force


def _at_spindle_harmonic(freq: float, spindle: float, sample_rate: float, window: tuple[int, int]) -> bool:
    """Whether ``freq`` [Hz] lies within two spectral bins of a spindle harmonic."""
    if not np.isfinite(freq) or freq <= 0:
        return False
    bin_hz = sample_rate / max(window[1] - window[0], 1)
    k = max(1, round(freq / spindle))
    return abs(freq - k * spindle) <= 2 * bin_hz


def spindle_harmonics(rec, spindle: float, orders: int) -> np.ndarray | None:
    """Amplitudes of Fx and Fy at spindle orders 1..``orders`` over the steady window [N].

    Each is the Fourier coefficient over a whole number of revolutions of the baseline-removed
    window (the forced response of a stable cut is periodic in the revolution)."""
    names = [n for n in ("Fx_N", "Fy_N") if n in rec.channels]
    if len(names) < 2:
        return None
    xs = [np.asarray(rec.channels[n], dtype=float) for n in names]
    win = steady_window(xs, rec.sample_rate, spindle)
    n = win.stop - win.start
    per_rev = rec.sample_rate / spindle
    revs = int(n // per_rev)
    if revs < 2:
        return None
    n = int(round(revs * per_rev))
    t = np.arange(n) / rec.sample_rate
    out = np.zeros((2, orders))
    for q, x in enumerate(xs):
        seg = remove_baseline(x, win)[win.start: win.start + n]
        for k in range(1, orders + 1):
            out[q, k - 1] = 2.0 / n * abs(np.sum(seg * np.exp(-2j * np.pi * k * spindle * t)))
    return out


def cut_geometry(obs: CutObservation, diameter: float) -> tuple[float, float, float]:
    """Feed per tooth [m] and entry, exit angles [rad] of a cut."""
    op = obs.operation
    geo = spec.operation_to_si(op)
    entry, exit_ = geo.immersion_angles(diameter)
    return geo.feed_per_tooth, entry, exit_
