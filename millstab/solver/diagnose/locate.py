"""Where the nominal model and the recordings differ, in words, with the cut ids.

Three kinds of residual are grouped against the cut covariates:

- labels: cuts that chatter below the predicted limit, or stay stable above it, counted per level
  of each categorical covariate (workpiece variant, temperature, feed, radial depth); a level is
  flagged when its count is improbable under the mismatch rate of the other levels (one-sided
  binomial test);
- chatter frequencies: observed frequencies clustered in bands of a few per cent, a band not near
  any mode of the model is flagged (the model cannot chatter there);
- mean forces: measured over predicted per temperature and feed, a level flagged when it departs
  from 1 by more than the scatter allows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .likelihood import Data, Prediction
from .observations import CutObservation

#: relative width of a chatter-frequency band [-]
BAND = 0.05
#: a chatter frequency within this relative distance of a model mode is "near" it: chatter
#: sits a few per cent above the mode's natural frequency, lobe by lobe
NEAR_MODE = 0.10
#: p-value below which a level's label mismatches are flagged
P_FLAG = 0.01
#: smallest relative departure of a level's mean forces from the law that is flagged [-]
FORCE_FLAG = 0.03


@dataclass(frozen=True)
class Finding:
    """One located residual structure.

    ``kind`` is ``"label"``, ``"frequency"`` or ``"force"``; ``covariate`` and ``level`` say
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
    out = _label_findings(obs, pred, data) + _frequency_findings(obs, data, mode_freqs) + _force_findings(obs, pred, data)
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
    idx = [i for i in range(len(obs)) if np.isfinite(data.freq[i])]
    if not idx:
        return []
    idx.sort(key=lambda i: data.freq[i])
    clusters, cur = [], [idx[0]]
    for i in idx[1:]:
        if data.freq[i] <= data.freq[cur[-1]] * (1 + BAND):
            cur.append(i)
        else:
            clusters.append(cur)
            cur = [i]
    clusters.append(cur)
    out = []
    for cl in clusters:
        f = float(np.median(data.freq[cl]))
        rel = np.abs(mode_freqs - f) / mode_freqs if mode_freqs.size else np.array([np.inf])
        if rel.min() <= NEAR_MODE:
            continue
        order = sorted(cl, key=lambda i: obs[i].index)
        ids = [obs[i].id for i in order]
        variants = tuple(sorted({obs[i].variant for i in cl}))
        nearest = f"nearest model mode {mode_freqs[np.argmin(rel)]:.0f} Hz" if mode_freqs.size else "no model mode"
        where = f" (workpiece {', '.join(variants)})" if variants else ""
        what = f"chatter at {f:.0f} Hz on cuts {id_span(ids)}{where}, not near any machine mode ({nearest})"
        out.append(Finding(kind="frequency", what=what, cuts=tuple(ids), significant=len(cl) >= 2,
                           value=f, variants=variants))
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
