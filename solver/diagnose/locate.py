"""Where the nominal model and the recordings differ, in words, with the cut ids.

Three kinds of residual are grouped against the cut covariates:

- labels: cuts that chatter below the predicted limit, or stay stable above it, counted per level
  of each categorical covariate (workpiece variant, temperature, feed, radial depth); a level is
  flagged when its count is improbable under the mismatch rate of the other levels (one-sided
  binomial test);
- chatter frequencies: an observed frequency not near any mode of the model (allowing a tooth
  harmonic and a half, the chatter family's spread) is one the model cannot chatter at; such
  cuts are gathered per workpiece variant;
- mean forces: measured over predicted per temperature and feed, a level flagged when it departs
  from 1 by more than the scatter allows;
- spectra: force at spindle harmonics between the tooth harmonics of stable cuts beyond what the
  model forces there (runout); a band where the recorded tooth harmonics stand above the force
  law's (a sensor resonance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from .likelihood import Data, Prediction
from .observations import CutObservation

#: relative width under which a group of chatter frequencies is given as one frequency [-]
BAND = 0.05
#: a chatter frequency within this relative distance of a model mode is "near" it: chatter
#: sits a few per cent above the mode's natural frequency, lobe by lobe
NEAR_MODE = 0.10
#: p-value below which a level's label mismatches are flagged
P_FLAG = 0.01
#: smallest relative departure of a level's mean forces from the law that is flagged [-]
FORCE_FLAG = 0.03
#: spindle-harmonic amplitude beyond the model's, relative to the largest tooth harmonic, that is
#: flagged [-] (the ratio criterion's own threshold is 0.10)
SPINDLE_FLAG = 0.05
#: amplification of the recorded tooth harmonics in a band, beyond the force law's, that is
#: flagged [-]: 30 %, several times the scatter of harmonic amplitudes of stable cuts
SENSOR_FLAG = 0.3


@dataclass(frozen=True)
class Finding:
    """One located residual structure.

    ``kind`` is ``"label"``, ``"frequency"``, ``"force"`` or ``"spectrum"``; ``covariate`` and ``level`` say
    where; ``value`` is the chatter frequency [Hz] of a frequency finding, the measured over
    predicted force ratio of a force finding, the mismatch count of a label finding.
    """

    kind: str
    what: str
    cuts: tuple[str, ...]
    significant: bool
    covariate: str = ""
    level: str = ""
    value: float = float("nan")
    variants: tuple[str, ...] = ()


def id_span(ids) -> str:
    """``c031-c036`` style: first and last id and the count in between."""
    ids = list(ids)
    if len(ids) <= 3:
        return ", ".join(ids)
    return f"{ids[0]}-{ids[-1]} ({len(ids)} cuts)"


def _levels(obs: list[CutObservation]) -> dict[str, list[str]]:
    cov = {
        "workpiece": [o.variant for o in obs],
        "temperature": [f"{o.operation.workpiece_temperature_degc:g} degC" for o in obs],
        "feed": [f"f_z = {o.operation.feed_per_tooth_mm:g} mm" for o in obs],
        "radial depth": [f"a_e = {o.operation.radial_depth_mm:g} mm" for o in obs],
    }
    return {k: v for k, v in cov.items() if len(set(v)) >= 2}


def locate(obs: list[CutObservation], pred: Prediction, data: Data, mode_freqs: np.ndarray) -> list[Finding]:
    """Residual structure of ``pred`` (the nominal model's predictions) against the observations.

    Parameters
    ----------
    obs : list of CutObservation
    pred : Prediction
        Predictions of the model under test.
    data : Data
        Observation arrays of ``obs``.
    mode_freqs : ndarray
        Natural frequencies of the model's modes [Hz].

    Returns
    -------
    list of Finding
        Significant findings first.
    """
    out = (_label_findings(obs, pred, data) + _frequency_findings(obs, data, mode_freqs)
           + _force_findings(obs, pred, data) + _spectrum_findings(obs, pred, data)
           + _sensor_findings(obs, pred, data))
    return sorted(out, key=lambda f: not f.significant)


def _label_findings(obs, pred, data) -> list[Finding]:
    lab = data.y >= 0
    predicted = (data.depth >= pred.limit).astype(int)
    kinds = {
        "chatter below the predicted limit": lab & (data.y == 1) & (predicted == 0),
        "stable above the predicted limit": lab & (data.y == 0) & (predicted == 1),
    }
    out = []
    covs = _levels(obs)
    for text, miss in kinds.items():
        if not miss.any():
            continue
        flagged_any = False
        for cov, values in covs.items():
            values = np.array(values)
            for level in sorted(set(values)):
                inside = values == level
                n_in, m_in = int((lab & inside).sum()), int((miss & inside).sum())
                n_out, m_out = int((lab & ~inside).sum()), int((miss & ~inside).sum())
                if m_in < 2 or n_in == 0:
                    continue
                p0 = max((m_out + 0.5) / (n_out + 1.0), 0.02)
                pval = float(stats.binom.sf(m_in - 1, n_in, p0))
                if pval < P_FLAG:
                    flagged_any = True
                    out.append(_label_entry(obs, miss & inside, text, f"{cov} {level}", cov, level, m_in, n_in, True))
        if not flagged_any:
            m, n = int(miss.sum()), int(lab.sum())
            # no covariate level stands out: flag the whole campaign when the mismatches are many
            out.append(_label_entry(obs, miss, text, "", "", "", m, n, m >= 3 and m >= 0.1 * n))
    return out


def _label_entry(obs, sel, text, where, cov, level, m, n, significant) -> Finding:
    ids = [o.id for o, s in zip(obs, sel) if s]
    rpm = [o.rpm for o, s in zip(obs, sel) if s]
    depth = [o.depth * 1e3 for o, s in zip(obs, sel) if s]
    rng = f"{min(rpm):g}-{max(rpm):g} rpm" if min(rpm) != max(rpm) else f"{rpm[0]:g} rpm"
    drng = f"{min(depth):g}-{max(depth):g} mm" if min(depth) != max(depth) else f"{depth[0]:g} mm"
    scope = f" on the {where} cuts" if where else ""
    what = f"{text}{scope}: {m} of {n} labelled cuts at {rng}, a_p {drng} ({id_span(ids)})"
    return Finding(kind="label", what=what, cuts=tuple(ids), significant=significant, covariate=cov,
                   level=level, value=float(m))


def _frequency_findings(obs, data, mode_freqs) -> list[Finding]:
    far = []
    for i in range(len(obs)):
        f = data.freq[i]
        if not np.isfinite(f):
            continue
        # a mode explains a peak within NEAR_MODE of it, or within a tooth harmonic and a half
        # (the largest peak of the chatter family f_c + k f_tooth need not be the one at f_c)
        reach = np.maximum(NEAR_MODE * mode_freqs, 1.5 * data.tooth[i])
        if mode_freqs.size == 0 or not np.any(np.abs(mode_freqs - f) <= reach):
            far.append(i)
    by_variant: dict[str, list[int]] = {}
    for i in far:
        by_variant.setdefault(obs[i].variant, []).append(i)
    out = []
    for variant, cl in sorted(by_variant.items()):
        fs = data.freq[cl]
        f = float(np.median(fs))
        ids = [obs[i].id for i in sorted(cl, key=lambda i: obs[i].index)]
        nearest = (f"nearest model mode {mode_freqs[np.argmin(np.abs(mode_freqs - f))]:.0f} Hz"
                   if mode_freqs.size else "no model mode")
        band = (f"{f:.0f} Hz" if fs.max() <= fs.min() * (1 + BAND)
                else f"{fs.min():.0f}-{fs.max():.0f} Hz (median {f:.0f} Hz)")
        what = f"chatter at {band} on cuts {id_span(ids)} (workpiece {variant}), not near any machine mode ({nearest})"
        out.append(Finding(kind="frequency", what=what, cuts=tuple(ids), significant=len(cl) >= 2,
                           value=f, variants=(variant,)))
    return out


def _force_findings(obs, pred, data) -> list[Finding]:
    fm = np.all(np.isfinite(data.force[:, :2]), axis=1)
    if fm.sum() < 2:
        return []
    cov = {
        "temperature": np.array([o.operation.workpiece_temperature_degc for o in obs]),
        "feed": np.array([o.operation.feed_per_tooth_mm for o in obs]),
    }
    out = []
    for name, values in cov.items():
        levels = sorted(set(values[fm]))
        if len(levels) < 2:
            levels = levels if name == "temperature" else []
        for level in levels:
            sel = fm & (values == level)
            P, F = pred.mean_force[sel, :2], data.force[sel, :2]
            pp = float(np.sum(P * P))
            if pp <= 0:
                continue
            ratio = float(np.sum(F * P) / pp)
            # scatter of the per-cut ratios gives the standard error of the level's ratio
            per = np.sum(F * P, axis=1) / np.maximum(np.sum(P * P, axis=1), 1e-300)
            se = float(np.std(per, ddof=1) / np.sqrt(per.size)) if per.size > 1 else 0.0
            if abs(ratio - 1) < FORCE_FLAG or abs(ratio - 1) < 3 * se:
                continue
            ids = [o.id for o, s in zip(obs, sel) if s]
            unit = "degC" if name == "temperature" else "mm"
            side = "below" if ratio < 1 else "above"
            what = (f"mean forces {abs(ratio - 1) * 100:.0f} % {side} the force law on the cuts at "
                    f"{name} {level:g} {unit} ({id_span(ids)})")
            out.append(Finding(kind="force", what=what, cuts=tuple(ids), significant=True, covariate=name,
                               level=f"{level:g}", value=ratio))
    return out


def _spectrum_findings(obs, pred, data) -> list[Finding]:
    """Forced spindle harmonics between the tooth harmonics that the model does not produce."""
    if data.harmonics is None or data.flutes < 2:
        return []
    hm = np.all(np.isfinite(data.harmonics[:, 0, :]), axis=1)
    if not hm.any():
        return []
    k = np.arange(1, data.harmonics.shape[2] + 1)
    free = (k % data.flutes) != 0
    meas = data.harmonics[:, :, free].max(axis=(1, 2))
    model = np.zeros_like(meas) if pred.harmonics is None else pred.harmonics[:, :, free].max(axis=(1, 2))
    tooth = data.harmonics[:, :, ~free].max(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        excess = (meas - model) / tooth
    sel = hm & (excess > SPINDLE_FLAG)
    if not sel.any():
        return []
    ids = [o.id for o, s in zip(obs, sel) if s]
    peaks = [o.id for o, s in zip(obs, sel) if s and o.runout_peaks]
    ratio = float(np.median(excess[sel]))
    what = (f"force at spindle harmonics between the tooth harmonics, {ratio * 100:.0f} % of the largest tooth "
            f"harmonic (median), on {len(ids)} of {int(hm.sum())} stable cuts with signals ({id_span(ids)}), more "
            "than the model forces there (runout or uneven pitch)")
    if peaks:
        what += f"; the ratio criterion took them for chatter on {id_span(peaks)}"
    return [Finding(kind="spectrum", what=what, cuts=tuple(ids), significant=len(ids) >= 2, value=ratio)]


def _sensor_findings(obs, pred, data) -> list[Finding]:
    """A frequency band where the recorded tooth harmonics stand above the force law's, relative to
    each cut's first tooth harmonic (a wrong cutting coefficient scales them all alike)."""
    if data.tooth_harmonics is None or pred.tooth_harmonics is None:
        return []
    pts = []  # (frequency, log ratio relative to the first harmonic, cut index)
    for i, (meas, p) in enumerate(zip(data.tooth_harmonics, pred.tooth_harmonics)):
        if meas is None or p is None:
            continue
        m = meas.shape[1]
        f = np.arange(1, m + 1) * data.tooth[i]
        for q in range(2):
            ok = (p[q] > 0.02 * p[q].max()) & (meas[q] > 0)
            if ok.sum() < 3 or not ok[0]:
                continue
            lr = np.log(meas[q][ok] / p[q][ok])
            pts += [(fk, r - lr[0], i) for fk, r in zip(f[ok][1:], lr[1:])]
    if len(pts) < 4:
        return []
    f = np.array([p[0] for p in pts])
    r = np.array([p[1] for p in pts])
    idx = np.array([p[2] for p in pts])
    edges = np.geomspace(f.min(), f.max() * 1.0001, max(2, int(np.log(f.max() / f.min()) / np.log(1.25)) + 1))
    best = None
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (f >= lo) & (f < hi)
        if sel.sum() < 4 or len(set(idx[sel])) < 2:
            continue
        med = float(np.median(r[sel]))
        if med > math.log(1 + SENSOR_FLAG) and (best is None or med > best[0]):
            best = (med, lo, hi, sel)
    if best is None:
        return []
    med, lo, hi, sel = best
    cuts = sorted(set(idx[sel]), key=lambda i: obs[i].index)
    ids = [obs[i].id for i in cuts]
    centre = float(np.sqrt(lo * hi))
    what = (f"tooth harmonics at {lo:.0f}-{hi:.0f} Hz recorded {math.exp(med):.2g} times what the force law "
            f"gives (against each cut's first tooth harmonic) on {id_span(ids)}: a resonance between the cut "
            "and the recording (force sensor or its mounting)")
    return [Finding(kind="spectrum", what=what, cuts=tuple(ids), significant=True, covariate="sensor",
                    value=centre)]
