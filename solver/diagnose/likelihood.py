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
import math
from dataclasses import dataclass, field

import numpy as np

from .. import spec
from ..dynamics.build import assemble_system
from ..errors import InvalidInputError
from ..identify.coefficients import mean_force_design
from ..stability import compute_lobes
from .observations import CutObservation, cut_geometry
from .spectrum import runout_harmonics


def _uniform(angles: np.ndarray) -> bool:
    pitch = np.diff(np.concatenate([angles, [2 * np.pi]]))
    return bool(np.allclose(pitch, pitch[0], rtol=0, atol=1e-9))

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


def with_workpiece_modes(system: dict, extra: list[dict] | None) -> dict:
    """The ``spec.System`` document ``system`` with the workpiece modes ``extra`` added (a copy;
    ``system`` itself when there are none)."""
    if not extra:
        return system
    doc = copy.deepcopy(system)
    wp = doc.get("workpiece") or {"modes": []}
    wp["modes"] = list(wp.get("modes") or []) + list(extra)
    doc["workpiece"] = wp
    return doc


@dataclass
class ModelState:
    """A model of the campaign: a wire system and workpiece modes added per variant.

    Parameters
    ----------
    system : dict
        ``spec.System`` as a plain document (``model_dump``).
    variant_modes : dict of str to list of dict
        Workpiece modes (``spec.Mode`` documents) acting on the cuts of each variant.
    sensor : dict, optional
        Force-sensor resonance ``{"resonance_hz", "damping_ratio"}`` between the cut and the
        recording (None: an ideal sensor); it shapes the recorded spectrum, not the cut.
    """

    system: dict
    variant_modes: dict[str, list[dict]] = field(default_factory=dict)
    sensor: dict | None = None

    def copy(self) -> "ModelState":
        return ModelState(copy.deepcopy(self.system), copy.deepcopy(self.variant_modes), copy.deepcopy(self.sensor))

    def system_doc(self, variant: str) -> dict:
        """The system document of the cuts of ``variant``."""
        return with_workpiece_modes(self.system, self.variant_modes.get(variant))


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
    harmonics : ndarray, shape (n, 2, K), optional
        Predicted Fx, Fy amplitudes at spindle orders 1..K of the cuts with measured ones [N].
    tooth_harmonics : list of ndarray or None, optional
        Predicted recorded Fx, Fy amplitudes at the tooth orders of each cut with measured ones
        (sensor included) [N].
    """

    limit: np.ndarray
    chatter_freq: np.ndarray
    mean_force: np.ndarray
    harmonics: np.ndarray | None = None
    tooth_harmonics: list | None = None


def sensor_gain(freq: np.ndarray, sensor: dict | None) -> np.ndarray:
    """|H(f)| of a unit-DC-gain second-order sensor (1 without one)."""
    freq = np.asarray(freq, dtype=float)
    if sensor is None:
        return np.ones_like(freq)
    r = freq / sensor["resonance_hz"]
    return 1.0 / np.abs(1 - r**2 + 2j * sensor["damping_ratio"] * r)


class Predictor:
    """Predicts every cut of a campaign for a model state, caching the stability boundaries."""

    def __init__(self, obs: list[CutObservation], max_depth: float, method: str = "zoa"):
        self.obs = obs
        self.max_depth = float(max_depth)
        self.method = method
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._harm_cache: dict[tuple, np.ndarray] = {}
        self._geometry: dict[tuple, tuple] = {}
        groups: dict[tuple, list[int]] = {}
        for i, o in enumerate(obs):
            groups.setdefault(o.condition, []).append(i)
        self.groups = groups
        self.evaluations = 0

    def boundary(self, doc: dict, operation: spec.Operation, omega: np.ndarray):
        """Depth limits [m] and chatter frequencies [Hz] of ``doc`` at speeds ``omega`` [rad/s]."""
        stab = copy.deepcopy(doc)
        # edge forces and runout are no part of the stability problem (build_problem): a change
        # of them alone reuses the boundary
        for k in ("kte_n_per_mm", "kre_n_per_mm", "kae_n_per_mm"):
            stab["cutting"][k] = 0.0
        stab["tool"]["runout_um"] = 0.0
        stab["tool"]["runout_angle_deg"] = 0.0
        key = json.dumps([stab, operation.model_dump(), omega.tolist(), self.method], sort_keys=True)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        system = spec.System.model_validate(stab)
        spec._check_pair(system, operation)
        si = assemble_system(spec.system_to_si(system, operation))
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
        tool = state.system["tool"]
        diameter, flutes = tool["diameter_mm"] * 1e-3, tool["flutes"]
        orders = 2 * flutes
        harm = np.zeros((n, 2, orders)) if any(o.harmonics is not None for o in self.obs) else None
        tooth_pred = [None] * n if any(o.tooth_harmonics is not None for o in self.obs) else None
        pitch = (np.full(flutes, 2 * np.pi / flutes) if tool.get("pitch_angles_deg") is None
                 else np.radians(np.asarray(tool["pitch_angles_deg"], dtype=float)))
        angles = np.concatenate([[0.0], np.cumsum(pitch)[:-1]])
        runout = tool.get("runout_um", 0.0) * 1e-6
        runout_angle = math.radians(tool.get("runout_angle_deg", 0.0))
        spindle_forced = runout > 0 or not _uniform(angles)
        for i, o in enumerate(self.obs):
            if not o.has_force:
                continue
            geo = self._geometry.get((i, flutes, diameter))
            if geo is None:
                fz, entry, exit_ = cut_geometry(o, diameter)
                geo = (fz, entry, exit_, mean_force_design(flutes, o.depth, fz, entry, exit_))
                self._geometry[(i, flutes, diameter)] = geo
            fz, entry, exit_, D = geo
            T = o.operation.workpiece_temperature_degc
            fac = 1.0 if law is None else float((law["scale_c_per_degc"] * T) ** (-law["exponent_b"])) if T > 0 else 1.0
            force[i] = D @ K * fac
            want_s = harm is not None and o.harmonics is not None and spindle_forced
            want_t = tooth_pred is not None and o.tooth_harmonics is not None
            if not (want_s or want_t):
                continue
            m = 0 if o.tooth_harmonics is None else o.tooth_harmonics.shape[1]
            top = max(orders, m * flutes)
            # one rigid revolution gives both the spindle and the tooth orders of the cut
            args = (tuple(angles), runout, runout_angle, o.depth, fz, entry, exit_, tuple(K * fac), top)
            h = self._harm_cache.get(args)
            if h is None:
                h = runout_harmonics(angles, runout, runout_angle, o.depth, fz, entry, exit_, K * fac, top)
                if len(self._harm_cache) > 100000:
                    self._harm_cache.clear()
                self._harm_cache[args] = h
            spindle_f = np.arange(1, top + 1) * o.rpm / 60.0
            gain = sensor_gain(spindle_f, state.sensor)
            if want_s:
                harm[i] = (h * gain)[:, :orders]
            if want_t:
                tooth_pred[i] = (h * gain)[:, flutes - 1: m * flutes: flutes]
        return Prediction(limit=limit, chatter_freq=freq, mean_force=force, harmonics=harm,
                          tooth_harmonics=tooth_pred)


@dataclass(frozen=True)
class Data:
    """Observation arrays of a campaign for the likelihood.

    ``y`` is 1 for chatter, 0 for stable, -1 unknown; ``freq`` the observed chatter frequency
    [Hz] (NaN none); ``force`` the measured mean force (n, 3) [N] (NaN none); ``tooth`` the
    tooth-passing frequency [Hz]; ``harmonics`` the measured Fx, Fy amplitudes at spindle orders
    (n, 2, 2 flutes) [N] (NaN none; None without any); ``tooth_harmonics`` per cut the measured
    amplitudes at the tooth orders (2, M) [N] or None.
    """

    depth: np.ndarray
    y: np.ndarray
    freq: np.ndarray
    force: np.ndarray
    tooth: np.ndarray
    harmonics: np.ndarray | None = None
    flutes: int = 1
    tooth_harmonics: list | None = None

    @staticmethod
    def of(obs: list[CutObservation], flutes: int = 1) -> "Data":
        y = np.array([{"chatter": 1, "stable": 0}.get(o.label, -1) for o in obs], dtype=int)
        harm = None
        if any(o.harmonics is not None for o in obs):
            harm = np.full((len(obs), 2, 2 * flutes), np.nan)
            for i, o in enumerate(obs):
                if o.harmonics is not None:
                    harm[i] = o.harmonics
        tooth = [o.tooth_harmonics for o in obs] if any(o.tooth_harmonics is not None for o in obs) else None
        return Data(
            harmonics=harm, flutes=flutes, tooth_harmonics=tooth,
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
    forces); ``sigma`` is the mean-force standard deviation used [N] and ``sigma_h`` the spindle-harmonic
    one; ``observations`` counts the labels, frequencies, force components and harmonic
    amplitudes that entered.
    """

    nll: float
    per_cut: np.ndarray
    sigma: float
    observations: int
    sigma_h: float = float("nan")
    sigma_t: float = float("nan")


def negative_log_likelihood(pred: Prediction, data: Data, mask: np.ndarray | None = None,
                            margin: float = LABEL_MARGIN, sigma: float | None = None,
                            sigma_h: float | None = None, sigma_t: float | None = None) -> Fit:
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
    sigma_h : float, optional
        Standard deviation of the spindle-harmonic amplitudes [N]; default likewise (floored at
        :data:`FORCE_FLOOR` times the RMS tooth-harmonic amplitude).
    sigma_t : float, optional
        Standard deviation of ln(recorded / predicted) tooth-harmonic amplitudes [-]; default
        likewise (floored at :data:`FORCE_FLOOR`).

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
    sh_used = float("nan")
    if data.harmonics is not None:
        hm = mask & np.all(np.isfinite(data.harmonics[:, 0, :]), axis=1)
        if np.any(hm):
            k = np.arange(1, data.harmonics.shape[2] + 1)
            free = (k % data.flutes) != 0  # non-tooth orders: zero without runout or uneven pitch
            meas = data.harmonics[hm][:, :, free]
            pr = np.zeros_like(meas) if pred.harmonics is None else pred.harmonics[hm][:, :, free]
            r = (meas - pr).reshape(meas.shape[0], -1)
            if sigma_h is None:
                tooth_amp = data.harmonics[hm][:, :, ~free]
                floor = FORCE_FLOOR * max(float(np.sqrt(np.mean(tooth_amp**2))) if tooth_amp.size else 0.0, 1e-12)
                sigma_h = max(float(np.sqrt(np.mean(r**2))), floor)
            sh_used = float(sigma_h)
            per[hm] += 0.5 * np.sum((r / sigma_h) ** 2 + np.log(2 * np.pi * sigma_h**2), axis=1)
            count += int(r.size)
    st_used = float("nan")
    if pred.tooth_harmonics is not None and data.tooth_harmonics is not None:
        rows = [(i, r) for i, r in ((i, _tooth_residual(data.tooth_harmonics[i], pred.tooth_harmonics[i]))
                                    for i in np.flatnonzero(mask)) if r is not None and r.size]
        if rows:
            if sigma_t is None:
                allr = np.concatenate([r for _, r in rows])
                sigma_t = max(float(np.sqrt(np.mean(allr**2))), FORCE_FLOOR)
            st_used = float(sigma_t)
            for i, r in rows:
                per[i] += 0.5 * float(np.sum((r / sigma_t) ** 2 + np.log(2 * np.pi * sigma_t**2)))
                count += int(r.size)
    return Fit(nll=float(per[mask].sum()), per_cut=per, sigma=s_used, observations=count, sigma_h=sh_used,
               sigma_t=st_used)


#: tooth harmonics below this fraction of a cut's largest predicted one are left out of the log
#: residuals (their logarithm would be noise)
TOOTH_FLOOR = 0.02


def _tooth_residual(meas: np.ndarray | None, pred: np.ndarray | None) -> np.ndarray | None:
    """ln(recorded / predicted) of the tooth harmonics the model predicts above TOOTH_FLOOR."""
    if meas is None or pred is None:
        return None
    keep = (pred > TOOTH_FLOOR * pred.max()) & (meas > 0)
    return np.log(meas[keep] / pred[keep])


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


def harmonic_nrmse(pred: Prediction, data: Data) -> float | None:
    """RMS residual of the spindle-harmonic amplitudes between the tooth harmonics over the RMS of
    the tooth-harmonic amplitudes, over the stable cuts with signals [-]."""
    if data.harmonics is None or data.flutes < 2:
        return None
    hm = np.all(np.isfinite(data.harmonics[:, 0, :]), axis=1)
    if not hm.any():
        return None
    k = np.arange(1, data.harmonics.shape[2] + 1)
    free = (k % data.flutes) != 0
    meas = data.harmonics[hm][:, :, free]
    pr = np.zeros_like(meas) if pred.harmonics is None else pred.harmonics[hm][:, :, free]
    tooth = data.harmonics[hm][:, :, ~free]
    scale = float(np.sqrt(np.mean(tooth**2))) if tooth.size else 0.0
    return float(np.sqrt(np.mean((meas - pr) ** 2)) / scale) if scale > 0 else None
