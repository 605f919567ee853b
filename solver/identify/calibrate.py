"""Calibration of a campaign: what the campaign itself measures, refitted before any hypothesis.

:func:`calibrate_campaign` returns the model a comparison of recordings with simulations starts
from, with the uncertainty of each part:

- machine modes refitted from the campaign's tool-point FRFs (:func:`~solver.dynamics.modal_fit.fit_modes`),
  matched to the nominal model's modes by direction and frequency so that the nominal model's
  mode count and directions are kept where two driving-point FRFs cannot tell more, with
  standard deviations from a local least-squares fit of each measured FRF;
- cutting coefficients from the mean forces of the stable cuts at the reference temperature,
  with edge terms only where a nested-model test says the cuts identify them
  (:func:`~.coefficients.fit_cutting_coefficients_tested`), and their covariance;
- the noise level of each force channel, estimated from the recordings' spectra;
- every recorded cut's label, ratio and chatter frequency recomputed with the spectrum-ratio
  criterion (:func:`~.chatter.spectrum_ratio`), with the harmonic features a simulation of the
  cut can be compared with.
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .. import spec
from ..dynamics.modal_fit import fit_modes
from ..errors import InvalidInputError
from ..io.campaign import CampaignData
from ..model import ModalSet
from .chatter import CHATTER_THRESHOLD, SpectrumFeatures, spectrum_ratio, sync_reference
from .windows import engaged_channels
from .coefficients import EDGE_TEST_ALPHA, CuttingCoefficients, MeanForceSample, fit_cutting_coefficients_tested

log = logging.getLogger(__name__)

#: a fitted mode stands for a nominal one within this relative frequency distance [-]
MODE_MATCH_TOLERANCE = 0.2
#: a fitted mode stands for a nominal one only if their directions are this close (|cos|) [-]
MODE_DIRECTION_MATCH = 0.7
#: the band of the spectrum where the recorded noise is read, as fractions of the Nyquist frequency
NOISE_BAND = (0.05, 0.6)


@dataclass(frozen=True)
class CutCalibration:
    """One recorded cut as the criterion sees it.

    Parameters
    ----------
    cut_id : str
    label : str
        ``"stable"`` or ``"chatter"``, recomputed from the recording.
    recorded_label : str or None
        The label the campaign gives.
    ratio : float
        The criterion's ratio [-] (:attr:`SpectrumFeatures.ratio`).
    chatter_frequency : float
        Frequency of the largest counted peak [Hz]; NaN for a stable cut.
    features : SpectrumFeatures
        Ratios, mean forces, tooth and spindle harmonic amplitudes.
    noise : dict of str to float
        Standard deviation of the white measurement noise of each channel [N].
    zeroed : bool or None
        Whether the recording's zero was read off it (:func:`~.baseline.remove_baselines`);
        None: not known.
    """

    cut_id: str
    label: str
    recorded_label: str | None
    ratio: float
    chatter_frequency: float
    features: SpectrumFeatures
    noise: dict[str, float]
    zeroed: bool | None = None


@dataclass(frozen=True)
class Calibration:
    """What a campaign measures of its own model.

    Parameters
    ----------
    modes : ModalSet or None
        Calibrated machine (tool-point) modes in SI: the nominal model's modes, each replaced by
        the FRF-fitted mode of the same direction nearest in frequency (within
        :data:`MODE_MATCH_TOLERANCE`); a nominal mode without such a match is kept. None without
        a nominal model and without FRFs.
    mode_std : ndarray, shape (n, 3)
        Standard deviations of ``omega_n`` [rad/s], ``zeta`` [-] and ``stiffness`` [N/m] of each
        mode; NaN for a mode kept from the nominal model.
    mode_source : tuple of str
        ``"frf"`` or ``"nominal"`` per mode.
    extra_modes : ModalSet or None
        FRF-fitted modes that match no nominal mode (e.g. a mode seen in both driving-point FRFs
        where the nominal model has it in one direction); not part of ``modes``.
    modal_fit_error : float
        Relative RMS residual of the modal fit over every FRF [-] (NaN without a fit).
    coefficients : CuttingCoefficients or None
        K_t, K_r, K_a [N/m²], K_te, K_re, K_ae [N/m] with ``covariance``, 95 % ``intervals``,
        ``edge_test`` (the nested-model decision) and ``noise`` (scatter of one cut's mean force
        per channel [N]). Edge terms the cuts do not identify are exactly 0 with zero variance.
        None when the campaign has too few stable cuts.
    reference_temperature : float or None
        Workpiece temperature of the cuts the coefficients come from [degC] (the campaign's most
        frequent one); the coefficients hold at it.
    noise : dict of str to float
        Median over the cuts of each channel's white-noise standard deviation [N]. A shop's chain
        scales its noise with each channel's range, so a cut's own level is in
        ``cuts[id].noise``.
    cuts : dict of str to CutCalibration
        Every cut with signals, in campaign order.
    sync_reference : float or None
        Once-per-revolution ratio of the shallow calibration cuts, when they show one
        (:func:`~.chatter.sync_reference`); pass it to :func:`~.chatter.spectrum_ratio` to label
        a simulated cut the way the recorded ones are.
    label_rule : str
        ``"non-tooth"`` or ``"asynchronous"`` (see :class:`~.chatter.SpectrumFeatures`).
    threshold : float
        The criterion's threshold.
    system : spec.System or None
        The nominal system with the calibrated modes and coefficients in place (the nominal
        temperature law and process damping are kept), ready for ``system_to_si`` or a lobe or
        simulation request. None without a nominal model.
    notes : tuple of str
        What was not calibrated and why, and the edge-term decision, in words.
    """

    modes: ModalSet | None
    mode_std: np.ndarray
    mode_source: tuple[str, ...]
    extra_modes: ModalSet | None
    modal_fit_error: float
    coefficients: CuttingCoefficients | None
    reference_temperature: float | None
    noise: dict[str, float]
    cuts: dict[str, CutCalibration]
    sync_reference: float | None
    label_rule: str
    threshold: float
    system: spec.System | None
    notes: tuple[str, ...]

    def features_of(self, channels: dict[str, np.ndarray], sample_rate: float, spindle_freq: float,
                    flutes: int) -> SpectrumFeatures:
        """The criterion on other signals (e.g. a simulated cut) under this campaign's rule, prepared
        as the recordings were (:func:`~.windows.engaged_channels`).

        Parameters
        ----------
        channels : dict of str to ndarray
            ``Fx_N``, ``Fy_N`` [N].
        sample_rate : float
            [Hz].
        spindle_freq : float
            [Hz].
        flutes : int

        Returns
        -------
        SpectrumFeatures
        """
        return spectrum_ratio(engaged_channels(channels, sample_rate, spindle_freq), sample_rate, spindle_freq,
                              flutes, sync_reference=self.sync_reference, threshold=self.threshold)


def channel_noise(sample_rate: float, features: SpectrumFeatures) -> dict[str, float]:
    """White-noise standard deviation of each channel, read off the spectrum between harmonics.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    features : SpectrumFeatures
        The criterion's result on the channels (its spectra are used).

    Returns
    -------
    dict of str to float
        [N], for each channel of ``features.amplitude``.

    Notes
    -----
    With a rectangular window on ``m`` samples, white noise of variance σ² gives bin amplitudes
    ``a = 2|X| / m`` with ``|X|²`` exponentially distributed of mean ``m σ²``, so the median of
    ``a²`` is ``4 ln 2 σ² / m``. The median over the asynchronous bins between
    :data:`NOISE_BAND` of the Nyquist frequency (above the chatter band's usual reach is not
    assumed: the median ignores a few chatter peaks) reads σ below the anti-alias filter.
    """
    m = features.samples
    n_rev = features.revolutions
    k = np.arange(features.freq.size)
    nyq = 0.5 * sample_rate
    band = (features.freq >= NOISE_BAND[0] * nyq) & (features.freq <= NOISE_BAND[1] * nyq) & (k % n_rev != 0)
    out = {}
    for c, a in features.amplitude.items():
        if band.sum() < 8:
            out[c] = float("nan")
            continue
        out[c] = float(np.sqrt(np.median(a[band] ** 2) * m / (4 * np.log(2))))
    return out


def calibrate_campaign(
    data: CampaignData,
    alpha: float = EDGE_TEST_ALPHA,
    threshold: float = CHATTER_THRESHOLD,
    edges: bool | None = None,
) -> Calibration:
    """Refit what a campaign measures: modes, cutting coefficients, noise and labels.

    Parameters
    ----------
    data : CampaignData
        A loaded campaign (:func:`~solver.io.read_campaign`).
    alpha : float
        Level of the nested-model test of edge terms.
    threshold : float
        The criterion's threshold.
    edges : bool, optional
        Force the edge-term decision (True: fit them, False: hold them at zero); None: the
        nested-model test decides.

    Returns
    -------
    Calibration

    Notes
    -----
    A campaign without FRFs keeps the nominal modes; without signals it has no labels,
    coefficients or noise; without a nominal model it has no tooth frequency, so no cut can be
    analysed. Each gap is stated in ``notes``; nothing raises for a missing part.
    """
    c = data.campaign
    notes: list[str] = []
    nominal = None if c.model is None else c.model.system

    modes, mode_std, source, extra, fit_err = _calibrate_modes(data, nominal, notes)

    cuts: dict[str, CutCalibration] = {}
    sref = None
    rule = "non-tooth"
    with_signals = [cut for cut in c.cuts if cut.id in data.recordings]
    if with_signals and nominal is None:
        notes.append("cuts: the campaign has no model, so the number of flutes (tooth frequency) is unknown")
    elif not with_signals:
        notes.append("cuts: no cut has signals; labels, coefficients and noise are not calibrated")
    if with_signals and nominal is not None:
        flutes = nominal.tool.flutes
        first: dict[str, SpectrumFeatures] = {}
        engaged: dict[str, dict[str, np.ndarray]] = {}
        for cut in with_signals:
            rec = data.recordings[cut.id]
            try:
                engaged[cut.id] = engaged_channels(rec.channels, rec.sample_rate, cut.spindle_speed_rpm / 60.0)
                first[cut.id] = spectrum_ratio(engaged[cut.id], rec.sample_rate, cut.spindle_speed_rpm / 60.0, flutes,
                                               threshold=threshold)
            except InvalidInputError as exc:
                notes.append(f"cuts: {cut.id} not analysed ({exc})")
        if first:
            shallow = min(cut.axial_depth_mm for cut in with_signals if cut.id in first)
            calib = [first[cut.id] for cut in with_signals
                     if cut.id in first and cut.axial_depth_mm <= shallow * (1 + 1e-9)]
            sref = sync_reference(calib, threshold)
            if sref is not None:
                rule = "asynchronous"
                notes.append(f"labels: the shallow calibration cuts show once-per-revolution content (ratio up to "
                             f"{sref:.3g}); only asynchronous content, and spindle harmonics above "
                             f"twice that, count as chatter")
        for cut in with_signals:
            if cut.id not in first:
                continue
            rec = data.recordings[cut.id]
            f = first[cut.id] if sref is None else spectrum_ratio(
                engaged[cut.id], rec.sample_rate, cut.spindle_speed_rpm / 60.0, flutes, sync_reference=sref,
                threshold=threshold)
            cuts[cut.id] = CutCalibration(
                cut_id=cut.id, label=f.label, recorded_label=cut.label, ratio=f.ratio,
                chatter_frequency=f.chatter_freq if f.chatter else float("nan"), features=f,
                noise=channel_noise(rec.sample_rate, f), zeroed=rec.zero_offsets is not None,
            )

    noise = {}
    for ch in ("Fx_N", "Fy_N", "Fz_N"):
        v = [cc.noise[ch] for cc in cuts.values() if ch in cc.noise and np.isfinite(cc.noise[ch])]
        if v:
            noise[ch] = float(np.median(v))

    coef, t_ref = _calibrate_coefficients(c, cuts, nominal, alpha, edges, notes)
    system = _system(nominal, modes, coef, notes) if nominal is not None else None
    if nominal is None:
        notes.append("system: the campaign has no nominal model")
    return Calibration(
        modes=modes, mode_std=mode_std, mode_source=source, extra_modes=extra, modal_fit_error=fit_err,
        coefficients=coef, reference_temperature=t_ref, noise=noise, cuts=cuts, sync_reference=sref,
        label_rule=rule, threshold=threshold, system=system, notes=tuple(notes),
    )


# ----------------------------------------------------------------------------------- modes
def _nominal_modes(nominal: spec.System | None) -> ModalSet | None:
    if nominal is None or not nominal.machine.modes:
        return None
    ms = nominal.machine.modes
    return ModalSet(
        omega_n=np.array([2 * np.pi * m.frequency_hz for m in ms]),
        zeta=np.array([m.damping_ratio for m in ms]),
        stiffness=np.array([m.stiffness_n_per_m for m in ms]),
        direction=np.array([m.direction_vector() for m in ms]),
    )


def _calibrate_modes(data: CampaignData, nominal: spec.System | None, notes: list[str]):
    nom = _nominal_modes(nominal)
    tool = [f for f in data.campaign.frfs if f.location == "tool" and f.id in data.frfs]
    empty = np.zeros((0, 3))
    if not tool:
        notes.append("machine: no tool-point FRF; the nominal modes are kept")
        if nom is None:
            return None, empty, (), None, float("nan")
        return nom, np.full((nom.count, 3), np.nan), ("nominal",) * nom.count, None, float("nan")
    frfs = [data.frfs[f.id] for f in tool]
    try:
        fit = fit_modes(frfs)
    except InvalidInputError as exc:
        notes.append(f"machine: modal fit failed ({exc}); the nominal modes are kept")
        if nom is None:
            return None, empty, (), None, float("nan")
        return nom, np.full((nom.count, 3), np.nan), ("nominal",) * nom.count, None, float("nan")
    fm = fit.modes
    std = _mode_std(frfs, fm)
    if nom is None:
        return fm, std, ("frf",) * fm.count, None, float(fit.overall_error)
    # greedy matching, closest pairs first: same direction, nearest frequency
    pairs = []
    for i in range(nom.count):
        for j in range(fm.count):
            cos = abs(float(nom.direction[i] @ fm.direction[j]))
            rel = abs(fm.omega_n[j] / nom.omega_n[i] - 1.0)
            if cos >= MODE_DIRECTION_MATCH and rel <= MODE_MATCH_TOLERANCE:
                pairs.append((rel, i, j))
    used_i, used_j, match = set(), set(), {}
    for rel, i, j in sorted(pairs):
        if i not in used_i and j not in used_j:
            match[i] = j
            used_i.add(i)
            used_j.add(j)
    om, ze, st, di, sd, src = [], [], [], [], [], []
    for i in range(nom.count):
        if i in match:
            j = match[i]
            om.append(fm.omega_n[j]); ze.append(fm.zeta[j]); st.append(fm.stiffness[j])
            # keep the nominal direction: two driving-point FRFs do not give an oblique one's sign
            di.append(nom.direction[i] if np.any(np.abs(nom.direction[i]) == 1.0) else fm.direction[j])
            sd.append(std[j]); src.append("frf")
        else:
            om.append(nom.omega_n[i]); ze.append(nom.zeta[i]); st.append(nom.stiffness[i])
            di.append(nom.direction[i]); sd.append(np.full(3, np.nan)); src.append("nominal")
            notes.append(f"machine: no fitted mode near the nominal {nom.omega_n[i] / 2 / np.pi:.1f} Hz mode; kept")
    rest = [j for j in range(fm.count) if j not in used_j]
    extra = None
    if rest:
        extra = ModalSet(fm.omega_n[rest], fm.zeta[rest], fm.stiffness[rest], fm.direction[rest])
        notes.append("machine: FRF modes without a nominal counterpart (not in the calibrated model): "
                     + ", ".join(f"{fm.omega_n[j] / 2 / np.pi:.1f} Hz along "
                                 f"{'xyz'[int(np.argmax(np.abs(fm.direction[j])))]}" for j in rest))
    modes = ModalSet(np.array(om), np.array(ze), np.array(st), np.array(di))
    return modes, np.array(sd).reshape(-1, 3), tuple(src), extra, float(fit.overall_error)


def _mode_std(frfs, modes: ModalSet) -> np.ndarray:
    """Standard deviations of (omega_n, zeta, stiffness) from a local fit of each driving-point FRF.

    Each mode is refitted on the driving-point FRF of the axis it points along most, together with
    the other modes of that FRF and a complex constant (upper residual); the noise is the robust
    scale of the complex residual; the covariance is the larger of the Gauss-Newton one and the
    heteroscedasticity-consistent sandwich at the optimum (inflated by the lag-1 autocorrelation
    of the residual, AR(1) factor (1 + ρ) / (1 - ρ)), and the
    difference between the local optimum and the joint fit is added in quadrature.
    """
    out = np.full((modes.count, 3), np.nan)
    for frf in frfs:
        if frf.excitation != frf.response:
            continue
        a = "xyz".index(frf.response)
        proj = modes.direction[:, a] ** 2
        mine = [j for j in range(modes.count) if proj[j] > 0.05]
        if not mine:
            continue
        f = np.asarray(frf.freq, dtype=float)
        h = np.asarray(frf.receptance, dtype=complex)
        fn = modes.omega_n[mine] / (2 * np.pi)
        keep = (f > 0) & (f >= 0.5 * fn.min()) & (f <= 1.5 * fn.max())
        f, h = f[keep], h[keep]
        if f.size < 3 * len(mine) + 4:
            continue
        g0 = proj[mine] / modes.stiffness[mine]
        p0 = np.concatenate([fn, modes.zeta[mine], g0, [0.0, 0.0]])
        scale = np.concatenate([fn, modes.zeta[mine], g0, [g0.max(), g0.max()]])
        nm = len(mine)

        def resid(p):
            q = p * scale
            r = f[:, None] / q[:nm][None, :]
            hm = np.sum(q[2 * nm:3 * nm][None, :] / (1 - r**2 + 2j * q[nm:2 * nm][None, :] * r), axis=1)
            hm = hm + q[3 * nm] + 1j * q[3 * nm + 1]
            d = hm - h
            return np.concatenate([d.real, d.imag])

        try:
            sol = least_squares(resid, p0 / scale, method="lm")
        except (ValueError, np.linalg.LinAlgError) as exc:
            log.warning("mode uncertainty: local fit of the %s FRF failed: %s", frf.response * 2, exc)
            continue
        r = sol.fun
        sigma = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        # noise correlated between neighbouring lines (smoothing, leakage) holds less information
        # than as many independent lines: inflate by the lag-1 autocorrelation's AR(1) factor
        half = r.size // 2
        rho = np.mean([np.corrcoef(p[:-1], p[1:])[0, 1] for p in (r[:half], r[half:])])
        rho = float(np.clip(np.nan_to_num(rho), 0.0, 0.95))
        J = sol.jac
        bread = np.linalg.pinv(J.T @ J)
        # noise that grows with the response (largest at the peaks, where the modes are read) is
        # caught by the heteroscedasticity-consistent sandwich (White 1980); the homoscedastic
        # form is the floor
        sandwich = bread @ (J.T * r**2) @ J @ bread * r.size / max(r.size - J.shape[1], 1)
        cov = np.maximum(sandwich, bread * sigma**2) * (1 + rho) / (1 - rho)
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) * scale
        q = sol.x * scale
        for n_i, j in enumerate(mine):
            if not np.isnan(out[j, 0]) and proj[j] < 0.5:
                continue
            rel_g = sd[2 * nm + n_i] / abs(q[2 * nm + n_i])
            # the local optimum and the joint fit differ by what the model leaves out (other
            # FRFs, residual terms): that difference is part of the uncertainty
            k_local = proj[j] / q[2 * nm + n_i]
            out[j] = (
                2 * np.pi * np.hypot(sd[n_i], q[n_i] - modes.omega_n[j] / (2 * np.pi)),
                np.hypot(sd[nm + n_i], q[nm + n_i] - modes.zeta[j]),
                np.hypot(rel_g * modes.stiffness[j], k_local - modes.stiffness[j]),
            )
    return out


# ----------------------------------------------------------------------------- coefficients
def _calibrate_coefficients(c, cuts: dict[str, CutCalibration], nominal, alpha, edges, notes):
    if nominal is None or not cuts:
        return None, None
    entries = {cut.id: cut for cut in c.cuts}
    stable = []
    for cid, cc in cuts.items():
        cut = entries[cid]
        op = c.operation_of(cut)
        if cc.label != "stable" or cut.label == "chatter" or op is None:
            continue
        if not ({"Fx_N", "Fy_N"} & set(cc.features.mean_force)):
            continue
        stable.append((cut, op, cc))
    if len(stable) < 2:
        notes.append(f"cutting: {len(stable)} stable cuts with forces; at least 2 are needed")
        return None, None
    temps = Counter(op.workpiece_temperature_degc for _, op, _ in stable)
    top = max(temps.values())
    t_ref = min(t for t, n in temps.items() if n == top)
    if len(temps) > 1:
        notes.append(f"cutting: coefficients from the {top} stable cuts at {t_ref:g} degC (the most frequent "
                     f"temperature); cuts at {', '.join(f'{t:g}' for t in sorted(temps) if t != t_ref)} degC not used")
    tool = nominal.tool
    samples = []
    for cut, op, cc in stable:
        if op.workpiece_temperature_degc != t_ref:
            continue
        geo = spec.operation_to_si(op)
        entry, exit_ = geo.immersion_angles(tool.diameter_mm * 1e-3)
        mf = cc.features.mean_force
        force = np.array([mf.get(ch, np.nan) for ch in ("Fx_N", "Fy_N", "Fz_N")])
        samples.append(MeanForceSample(
            cut_id=cut.id, flutes=tool.flutes, axial_depth=cut.axial_depth_mm * 1e-3,
            feed_per_tooth=geo.feed_per_tooth, entry=entry, exit=exit_, temperature=t_ref, force=force,
            spindle_speed=float(cut.spindle_speed_rpm), zeroed=cc.zeroed,
        ))
    try:
        coef = fit_cutting_coefficients_tested(samples, alpha=alpha, edges=edges)
    except InvalidInputError as exc:
        notes.append(f"cutting: not fitted ({exc})")
        return None, None
    notes.append(f"cutting: {coef.edge_test.note}")
    return coef, float(t_ref)


def _system(nominal: spec.System, modes: ModalSet | None, coef: CuttingCoefficients | None, notes) -> spec.System:
    doc = nominal.model_dump()
    if modes is not None and modes.count:
        doc["machine"] = {"modes": [
            {"frequency_hz": float(modes.omega_n[j] / (2 * np.pi)), "damping_ratio": float(modes.zeta[j]),
             "stiffness_n_per_m": float(modes.stiffness[j]), "direction": _direction(modes.direction[j])}
            for j in range(modes.count)
        ], "frf": None}
    if coef is not None:
        cut = doc["cutting"]
        v = np.nan_to_num(coef.values)
        cut["kt_n_per_mm2"] = float(v[0] * 1e-6)
        cut["kr_n_per_mm2"] = float(max(v[1], 0.0) * 1e-6)
        cut["kte_n_per_mm"] = float(max(v[3], 0.0) * 1e-3)
        cut["kre_n_per_mm"] = float(max(v[4], 0.0) * 1e-3)
        if coef.identified[2]:
            cut["ka_n_per_mm2"] = float(v[2] * 1e-6)
            cut["kae_n_per_mm"] = float(max(v[5], 0.0) * 1e-3)
    try:
        return spec.System.model_validate(doc)
    except ValueError as exc:
        notes.append(f"system: the calibrated model is not a valid system ({exc}); the nominal one is given")
        return nominal


def _direction(d: np.ndarray):
    for k in range(3):
        if abs(d[k]) > 1 - 1e-9:
            return "xyz"[k]
    return [float(x) for x in d / np.linalg.norm(d)]


__all__ = ["Calibration", "CutCalibration", "calibrate_campaign", "channel_noise"]
