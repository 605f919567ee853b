"""Fitting candidate effects and choosing among them.

Each candidate is fitted by maximum likelihood: every starting point is evaluated, the best is
polished locally (bounded Brent for one parameter, Nelder-Mead for more, parameters clipped to
their bounds). Selection is greedy forward: from the nominal model, the candidate with the lowest
change of the Bayesian information criterion is added while it lowers the BIC by more than
:data:`BIC_EVIDENCE` and also improves the cross-validated log-likelihood of held-out cuts; the
search repeats from the improved model until no candidate qualifies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from .effects import Candidate
from .likelihood import LABEL_MARGIN, Data, ModelState, Predictor, negative_log_likelihood

#: BIC decrease required to select an effect: 6 is "strong" evidence on the Kass & Raftery (1995)
#: scale (a Bayes factor of about 20)
BIC_EVIDENCE = 6.0
#: folds of the cross-validation
FOLDS = 5
#: smallest cross-validated gain, in nats per held-out observation, to select an effect
MIN_CV_GAIN = 0.0


@dataclass(frozen=True)
class FittedCandidate:
    """A fitted candidate: parameters, model, likelihood, and its scores against the current model."""

    candidate: Candidate
    theta: np.ndarray
    state: ModelState
    nll: float
    delta_bic: float
    cv_gain: float | None = None


def fit_candidate(cand: Candidate, current: ModelState, predictor: Predictor, data: Data,
                  mask: np.ndarray | None = None, starts: list[np.ndarray] | None = None,
                  margin: float = LABEL_MARGIN) -> tuple[np.ndarray, float]:
    """Maximum-likelihood parameters of ``cand`` on the cuts in ``mask``; returns (theta, nll)."""

    def nll(theta) -> float:
        th = cand.clip(np.atleast_1d(theta))
        return negative_log_likelihood(predictor.predict(cand.apply(current, th)), data, mask, margin).nll

    pts = starts if starts is not None else cand.starts
    vals = [nll(p) for p in pts]
    best = int(np.argmin(vals))
    theta, value = cand.clip(pts[best]), vals[best]
    if cand.n_params == 1:
        lo, hi = cand.bounds[0]
        grid = sorted(float(p[0]) for p in pts)
        # bracket: the neighbouring starting points of the best one
        k = grid.index(float(pts[best][0]))
        a = grid[k - 1] if k > 0 else lo
        b = grid[k + 1] if k + 1 < len(grid) else hi
        if b - a <= 0:
            a, b = lo, hi
        res = optimize.minimize_scalar(lambda x: nll([x]), bounds=(a, b), method="bounded",
                                       options={"xatol": 1e-4 * max(hi - lo, 1e-12)})
        if res.fun < value:
            theta, value = cand.clip([res.x]), float(res.fun)
    else:
        scale = np.array([max(h - l, 1e-12) for l, h in cand.bounds])
        simplex = [theta] + [theta + 0.05 * scale * e for e in np.eye(cand.n_params)]
        res = optimize.minimize(nll, theta, method="Nelder-Mead",
                                options={"initial_simplex": np.array(simplex), "xatol": 1e-4, "fatol": 1e-3,
                                         "maxiter": 200 * cand.n_params})
        if res.fun < value:
            theta, value = cand.clip(res.x), float(res.fun)
    return theta, value


def folds(data: Data, k: int = FOLDS, seed: int = 0) -> list[np.ndarray]:
    """Test masks of a k-fold split over the cuts that carry an observation (fixed seed)."""
    informative = np.flatnonzero(
        (data.y >= 0) | np.isfinite(data.freq) | np.all(np.isfinite(data.force[:, :2]), axis=1))
    rng = np.random.default_rng(seed)
    perm = rng.permutation(informative)
    k = max(2, min(k, perm.size))
    out = []
    for j in range(k):
        m = np.zeros(data.depth.size, dtype=bool)
        m[perm[j::k]] = True
        out.append(m)
    return out


def cross_validated_gain(cand: Candidate, theta_full: np.ndarray, current: ModelState, predictor: Predictor,
                         data: Data, margin: float = LABEL_MARGIN) -> float:
    """Mean gain in held-out log-likelihood per held-out observation of ``cand`` over ``current`` [nats].

    Each fold refits the candidate on the other folds (started at the full-data optimum and at
    the candidate's own starting points' best) and scores both models on the held-out cuts, the
    mean-force scatter taken from the training cuts.
    """
    base_pred = predictor.predict(current)
    gain, count = 0.0, 0
    for test in folds(data):
        train = ~test
        theta, _ = fit_candidate(cand, current, predictor, data, train, starts=[theta_full], margin=margin)
        new_pred = predictor.predict(cand.apply(current, theta))
        t_new = negative_log_likelihood(new_pred, data, train, margin)
        t_old = negative_log_likelihood(base_pred, data, train, margin)
        f_new = negative_log_likelihood(new_pred, data, test, margin, _known(t_new.sigma), _known(t_new.sigma_h),
                                        _known(t_new.sigma_t))
        f_old = negative_log_likelihood(base_pred, data, test, margin, _known(t_old.sigma), _known(t_old.sigma_h),
                                        _known(t_old.sigma_t))
        gain += f_old.nll - f_new.nll
        count += f_new.observations
    return gain / max(count, 1)


def _known(v: float) -> float | None:
    return None if math.isnan(v) else v


def bic(nll: float, n_params: int, observations: int) -> float:
    """Bayesian information criterion 2 nll + k ln n."""
    return 2.0 * nll + n_params * math.log(max(observations, 1))


def profile_interval(cand: Candidate, current: ModelState, predictor: Predictor, data: Data, theta: np.ndarray,
                     nll_min: float, margin: float = LABEL_MARGIN, level: float = 1.92) -> tuple[float, float]:
    """95 % likelihood interval of a one-parameter candidate: where the NLL rises by ``level``
    (half the 95 % quantile of chi-square with one degree of freedom) above its minimum; a side
    that does not rise that much within the bounds ends at the bound."""

    def rise(x: float) -> float:
        th = cand.clip([x])
        fit = negative_log_likelihood(predictor.predict(cand.apply(current, th)), data, None, margin)
        return fit.nll - nll_min - level

    lo, hi = cand.bounds[0]
    x0 = float(theta[0])
    ends = []
    for edge in (lo, hi):
        if edge == x0 or rise(edge) < 0:
            ends.append(float(edge))
        else:
            ends.append(float(optimize.brentq(rise, min(x0, edge), max(x0, edge), xtol=1e-4 * (hi - lo))))
    return ends[0], ends[1]
