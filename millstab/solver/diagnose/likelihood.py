"""Predictions of a (modified) model for every cut, and their likelihood given the observations.

The label of a cut is modelled as a Bernoulli draw with a smooth margin around the predicted
limit, ``P(chatter) = logistic(ln(a / a_lim) / s)``: a cut at the limit is a coin toss, and a
cut one margin ``s`` (relative depth) beyond it chatters with odds e. The limit is the
zero-order (Altintas-Budak) boundary of the model at the cut's speed and condition, which takes
milliseconds, so the likelihood can sit inside an optimiser. A chatter cut with an observed
frequency adds a term for the predicted chatter frequency at its speed (capped, so that a peak
the model puts at another harmonic cannot dominate); a stable cut with force signals adds a
Gaussian term for its mean force against the force law (seed paper eq. 9 with its temperature
factor).
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..errors import InvalidInputError
from ..identify.coefficients import mean_force_design
from ..stability import compute_lobes
from .observations import CutObservation, cut_geometry

#: default label margin s: campaigns step the depth by 0.5 mm around limits of 1.5-3 mm, i.e.
#: by 0.15-0.3 in ln(a); s = 0.1 makes a cut one step beyond the limit chatter with p ~ 0.9
LABEL_MARGIN = 0.1
#: relative standard deviation of an observed chatter frequency against the model's prediction at
#: the cut's speed (ZOA's chatter frequencies are within a few per cent of the time domain's)
FREQ_SIGMA = 0.03
#: cap on a chatter-frequency term (in sigmas): a peak read at a neighbouring harmonic costs at most this
FREQ_CAP = 3.0
#: floor of the mean-force standard deviation, relative to the RMS mean force: the seed paper
#: measures its dynamometer's static accuracy as about 1 % (section 2.5.2)
FORCE_FLOOR = 0.01


@dataclass
class ModelState:
    """A model of the campaign: a wire system and workpiece modes added per variant.

    Parameters
    ----------
    system : dict
        ``spec.System`` as a plain document (``model_dump``).
    variant_modes : dict of str to list of dict
        Workpiece modes (``spec.Mode`` documents) acting on the cuts of each variant.
    """

    system: dict
    variant_modes: dict[str, list[dict]] = field(default_factory=dict)

    def copy(self) -> "ModelState":
        return ModelState(copy.deepcopy(self.system), copy.deepcopy(self.variant_modes))

    def system_doc(self, variant: str) -> dict:
        """The system document of the cuts of ``variant``."""
        extra = self.variant_modes.get(variant) or []
        if not extra:
            return self.system
        doc = copy.deepcopy(self.system)
        wp = doc.get("workpiece") or {"modes": []}
        wp["modes"] = list(wp.get("modes") or []) + list(extra)
        doc["workpiece"] = wp
        return doc


@dataclass(frozen=True)
class Prediction:
    """Model predictions for every cut (same order as the observations).

    Parameters
    ----------
    limit : ndarray
        Predicted axial depth limit [m]; ``max_depth`` where stable up to the search limit.
    chatter_freq : ndarray
        Chatter frequency at the limit [Hz]; NaN where there is none.
    mean_force : ndarray, shape (n, 3)
        Predicted mean workpiece force [N].
    """

    limit: np.ndarray
    chatter_freq: np.ndarray
    mean_force: np.ndarray


class Predictor:
    """Predicts every cut of a campaign for a model state, caching the stability boundaries."""

    def __init__(self, obs: list[CutObservation], max_depth: float, method: str = "zoa"):
        self.obs = obs
        self.max_depth = float(max_depth)
        self.method = method
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        groups: dict[tuple, list[int]] = {}
        for i, o in enumerate(obs):
            groups.setdefault(o.condition, []).append(i)
        self.groups = groups
        self.evaluations = 0

    def boundary(self, doc: dict, operation: spec.Operation, omega: np.ndarray):
        """Depth limits [m] and chatter frequencies [Hz] of ``doc`` at speeds ``omega`` [rad/s]."""
        stab = copy.deepcopy(doc)
        for k in ("kte_n_per_mm", "kre_n_per_mm", "kae_n_per_mm"):  # no part of the stability problem
            stab["cutting"][k] = 0.0
        key = json.dumps([stab, operation.model_dump(), omega.tolist(), self.method], sort_keys=True)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        system = spec.System.model_validate(doc)
        spec._check_pair(system, operation)
        si = spec.system_to_si(system, operation)
        lobes = compute_lobes(si, omega, self.max_depth, self.method)
        self.evaluations += 1
        lim = np.where(np.isfinite(lobes.depth_limit), lobes.depth_limit, self.max_depth)
        out = (np.minimum(lim, self.max_depth), np.asarray(lobes.chatter_freq, dtype=float))
        if len(self._cache) > 20000:
            self._cache.clear()
        self._cache[key] = out
        return out

    def predict(self, state: ModelState) -> Prediction:
        """Predictions of ``state`` for every cut."""
        n = len(self.obs)
        limit, freq, force = np.empty(n), np.full(n, np.nan), np.zeros((n, 3))
        for (variant, *_), idx in self.groups.items():
            doc = state.system_doc(variant)
            op = self.obs[idx[0]].operation
            omega = np.unique([self.obs[i].spindle_speed for i in idx])
            try:
                lim, fc = self.boundary(doc, op, omega)
            except (InvalidInputError, ValueError):
                # a parameter outside the model's domain: the model predicts nothing useful there
                lim, fc = np.full(omega.size, np.nan), np.full(omega.size, np.nan)
            pos = np.searchsorted(omega, [self.obs[i].spindle_speed for i in idx])
            limit[idx], freq[idx] = lim[pos], fc[pos]
        cutting = state.system["cutting"]
        law = cutting.get("temperature_law")
        K = np.array([cutting["kt_n_per_mm2"] * 1e6, cutting["kr_n_per_mm2"] * 1e6, cutting["ka_n_per_mm2"] * 1e6,
                      cutting["kte_n_per_mm"] * 1e3, cutting["kre_n_per_mm"] * 1e3, cutting["kae_n_per_mm"] * 1e3])
        diameter = state.system["tool"]["diameter_mm"] * 1e-3
        flutes = state.system["tool"]["flutes"]
        for i, o in enumerate(self.obs):
            if not o.has_force:
                continue
            fz, entry, exit_ = cut_geometry(o, diameter)
            T = o.operation.workpiece_temperature_degc
            fac = 1.0 if law is None else float((law["scale_c_per_degc"] * T) ** (-law["exponent_b"])) if T > 0 else 1.0
            force[i] = mean_force_design(flutes, o.depth, fz, entry, exit_) @ K * fac
        return Prediction(limit=limit, chatter_freq=freq, mean_force=force)


@dataclass(frozen=True)
class Data:
    """Observation arrays of a campaign for the likelihood.

    ``y`` is 1 for chatter, 0 for stable, -1 unknown; ``freq`` the observed chatter frequency
    [Hz] (NaN none); ``force`` the measured mean force (n, 3) [N] (NaN none); ``tooth`` the
    tooth-passing frequency [Hz].
    """

    depth: np.ndarray
    y: np.ndarray
    freq: np.ndarray
    force: np.ndarray
    tooth: np.ndarray

    @staticmethod
    def of(obs: list[CutObservation], flutes: int = 1) -> "Data":
        y = np.array([{"chatter": 1, "stable": 0}.get(o.label, -1) for o in obs], dtype=int)
        return Data(
            depth=np.array([o.depth for o in obs]), y=y,
            tooth=np.array([o.rpm / 60.0 * flutes for o in obs]),
            freq=np.array([o.chatter_freq if o.label == "chatter" else np.nan for o in obs]),
            force=np.array([o.mean_force for o in obs]).reshape(len(obs), 3),
        )

    @property
    def force_rms(self) -> float:
        f = self.force[:, :2]
        f = f[np.all(np.isfinite(f), axis=1)]
        return float(np.sqrt(np.mean(f**2))) if f.size else 0.0


@dataclass(frozen=True)
class Fit:
    """Negative log-likelihood of a prediction and its parts.

    ``per_cut`` holds the label and frequency terms of each cut (force terms added for cuts with
    forces); ``sigma`` is the mean-force standard deviation used [N]; ``observations`` counts the
    labels, frequencies and force components that entered.
    """

    nll: float
    per_cut: np.ndarray
    sigma: float
    observations: int


def negative_log_likelihood(pred: Prediction, data: Data, mask: np.ndarray | None = None,
                            margin: float = LABEL_MARGIN, sigma: float | None = None) -> Fit:
    """Negative log-likelihood of the observed cuts in ``mask`` under ``pred``.

    Parameters
    ----------
    pred : Prediction
    data : Data
    mask : ndarray of bool, optional
        Cuts that enter (default all).
    margin : float
        Label margin s [-] (relative depth).
    sigma : float, optional
        Mean-force standard deviation [N]; default the maximum-likelihood value over the cuts in
        ``mask``, floored at :data:`FORCE_FLOOR` times the RMS mean force.

    Returns
    -------
    Fit
    """
    n = data.depth.size
    mask = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    per = np.zeros(n)
    count = 0
    lab = mask & (data.y >= 0)
    if np.any(lab):
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.log(data.depth[lab] / pred.limit[lab]) / margin
        z = np.where(np.isfinite(z), z, 0.0)  # no prediction: a coin toss
        yv = data.y[lab]
        # -log p(chatter) = log(1 + e^-z), -log p(stable) = log(1 + e^z)
        per[lab] += np.where(yv == 1, np.logaddexp(0.0, -z), np.logaddexp(0.0, z))
        count += int(lab.sum())
    fq = mask & np.isfinite(data.freq)
    if np.any(fq):
        fo, fp, ft = data.freq[fq], pred.chatter_freq[fq], data.tooth[fq]
        # chatter shows as a family f_c + k f_tooth; the largest peak of a recording may be the
        # neighbour of the one the model predicts, so one tooth harmonic either way is allowed
        dev = np.min(np.abs(fo[:, None] + np.array([-1.0, 0.0, 1.0])[None, :] * ft[:, None] - fp[:, None]), axis=1)
        with np.errstate(invalid="ignore"):
            zf = np.where(np.isfinite(fp), dev / (FREQ_SIGMA * fp), FREQ_CAP)
        per[fq] += 0.5 * np.minimum(zf**2, FREQ_CAP**2)
        count += int(fq.sum())
    fm = mask & np.all(np.isfinite(data.force[:, :2]), axis=1)
    s_used = float("nan")
    if np.any(fm):
        r = data.force[fm, :2] - pred.mean_force[fm, :2]
        if sigma is None:
            floor = FORCE_FLOOR * max(data.force_rms, 1e-12)
            sigma = max(float(np.sqrt(np.mean(r**2))), floor)
        s_used = float(sigma)
        per[fm] += 0.5 * np.sum((r / sigma) ** 2 + np.log(2 * np.pi * sigma**2), axis=1)
        count += 2 * int(fm.sum())
    return Fit(nll=float(per[mask].sum()), per_cut=per, sigma=s_used, observations=count)


def label_accuracy(pred: Prediction, data: Data) -> float | None:
    """Fraction of labelled cuts whose predicted label (chatter at or above the limit) is the observed one."""
    lab = data.y >= 0
    if not np.any(lab):
        return None
    predicted = (data.depth[lab] >= pred.limit[lab]).astype(int)
    return float(np.mean(predicted == data.y[lab]))


def force_nrmse(pred: Prediction, data: Data) -> float | None:
    """RMS of the mean-force residuals (Fx, Fy) over the RMS of the measured mean forces [-]."""
    fm = np.all(np.isfinite(data.force[:, :2]), axis=1)
    if not np.any(fm) or data.force_rms <= 0:
        return None
    r = data.force[fm, :2] - pred.mean_force[fm, :2]
    return float(np.sqrt(np.mean(r**2)) / data.force_rms)
