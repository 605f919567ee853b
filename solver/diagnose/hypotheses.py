"""The effects of the vocabulary as models the time-domain simulator runs, each fitted by a search
steered by what the effect can change, and judged by the per-cut likelihood of its simulation.

What each effect can and cannot do decides where its search looks and which cuts it may change:

- ``temperature_softening`` scales the force law by (c T)^-b: mean forces fall with temperature,
  limits rise; it leaves the reference-temperature cuts as they are.
- ``edge_forces`` adds rubbing forces independent of the chip: mean forces with an intercept in
  the feed; limits unchanged.
- ``runout`` gives the flutes unequal chips: once-per-revolution harmonics in the forces.
- ``sensor_dynamics`` shapes every recorded harmonic by one transfer, on every fixture; the cut
  itself (stability, chatter frequency) is untouched.
- ``workpiece_mode`` adds a mode on one fixture's cuts only.
- ``process_damping`` damps vibration in proportion to 1/V: limits rise at low cutting speed.
- ``cross_coupling`` turns the machine modes' directions: limits and chatter frequencies move,
  mean forces do not.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy import optimize

from .. import spec
from .features import CHATTER_THRESHOLD
from .simulated import (
    CAP,
    COMB_SPAN,
    FOLDS,
    FREQ_SIGMA,
    HARMONIC_FLOOR,
    frequency_residual,
    harmonic_chi2,
    line_search,
    Case,
    ForceFit,
    Scatter,
    Simulator,
    State,
    _set_cutting,
    best_window,
    fit_forces,
    profile_coefficients,
    stable_force_cuts,
    window,
    window_logliks,
)
from .spectrum import runout_harmonics

log = logging.getLogger(__name__)

#: at most this many cuts steer a search that simulates (the most informative ones)
STEER_CUTS = 6
#: a workpiece mode is sought only at frequencies at least this far from every machine mode [-]
WORKPIECE_AWAY = 0.1


@dataclass
class Outcome:
    """A fitted effect and its per-cut evidence."""

    effect: str
    parameters: dict
    state: State
    n_params: int
    ll: np.ndarray
    seed: str = ""
    cv_ll: np.ndarray | None = None
    delta_bic: float = float("nan")
    cv_gain: float | None = None
    #: label predicted for each cut by the effect fitted without that cut's fold
    cv_labels: dict[int, str] | None = None
    #: the cuts the effect's parameters act on, when fewer than the campaign's (a mode of one
    #: fixture acts on that fixture's cuts only): the sample size of its BIC penalty
    n_cuts: int | None = None
    #: observations other than the cuts (a turned mode the FRFs show): their number, their
    #: log-likelihood gain over the baseline, and that gain with each predicted by a fit without it
    n_extra: int = 0
    extra_gain: float = 0.0
    extra_cv_gain: float = 0.0


@dataclass
class Context:
    cases: list[Case]
    sim: Simulator
    base: State
    ll0: np.ndarray
    sims0: dict
    scatter: Scatter
    flutes: int
    t_ref: float
    tool: spec.Tool
    K: np.ndarray  # calibrated Kt, Kr, Kte, Kre (SI)
    #: the calibration's fit of Kt and Kr to the mean forces, before their profile (None: not fitted)
    ff: ForceFit | None = None
    #: the baseline's log-likelihood of every cut at every warm-up (:func:`.simulated.window_logliks`)
    ll0_windows: np.ndarray | None = None

    #: the warm-up of the last evaluation (an index of :func:`.simulated.window`), at first the
    #: baseline's
    window: int = -1

    def __post_init__(self):
        if self.ll0_windows is None:
            self.ll0_windows = window_logliks(self.cases, self.sims0, self.scatter, self.flutes,
                                              range(len(self.cases)))
        self.window = best_window(self.ll0_windows)

    def labels(self, sims: dict) -> dict[int, str]:
        """Predicted label per simulated cut, read at the warm-up of the last evaluation (a
        simulation outside the model's domain: chatter)."""
        return {i: (window(s, self.window).label if s is not None else "chatter") for i, s in sims.items()}

    def evaluate(self, state: State, idx) -> np.ndarray:
        """Per-cut log-likelihood of every cut at the warm-up that suits ``state`` best (a profile
        over the campaign's warm-up, one for all its cuts); those outside ``idx`` keep the
        baseline's at that warm-up."""
        sims = self.sim.run(state, list(idx))
        ids = list(sims)
        lls = self.ll0_windows.copy()
        if ids:
            lls[:, ids] = window_logliks(self.cases, sims, self.scatter, self.flutes, ids)
        self.window = best_window(lls)
        return lls[self.window]


def folds(n: int, idx, k: int = FOLDS, seed: int = 0) -> list[list[int]]:
    perm = list(np.random.default_rng(seed).permutation(list(idx)))
    k = max(2, min(k, len(perm)))
    return [sorted(int(v) for v in perm[j::k]) for j in range(k)]


def analytic_cv(ctx: Context, fit: Callable[[list[int], list[int]], tuple[State, dict] | None], pool: list[int],
                affected: list[int]) -> tuple[np.ndarray, dict[int, str]]:
    """Held-out per-cut log-likelihood and predicted label: every affected cut simulated with the
    effect fitted without its fold (the other cuts keep the baseline's). ``fit(train, held)`` fits
    on the ``train`` cuts of ``pool``; ``held`` are the fold's cuts, which no part of it may use."""
    cv = ctx.ll0.copy()
    labels = ctx.labels(ctx.sims0)
    for test in folds(len(ctx.cases), affected):
        train = [i for i in pool if i not in test]
        res = fit(train, test)
        if res is None:
            continue
        ll = ctx.evaluate(res[0], test)
        cv[test] = ll[test]
        labels.update(ctx.labels(ctx.sim.run(res[0], test)))
    return cv, labels


def profile_scalar(ctx: Context, make: Callable[[float], State], x0: float, sd: float, idx: list[int],
                   lo: float, hi: float) -> float:
    """A steered estimate ``x0`` (standard error ``sd``) moved to where the cuts ``idx``, simulated
    at ``x0`` + t ``sd`` (the steps of :func:`~.simulated.line_search`, within [lo, hi]), support
    it best under their log-likelihood plus the estimate's Gaussian prior: the forces and the
    limits of the cuts combined."""
    if not (sd > 0 and math.isfinite(sd)) or not idx:
        return x0

    def score(t):
        return float(np.sum(ctx.evaluate(make(x0 + t * sd), idx)[idx])) - 0.5 * t * t

    best, _ = line_search(score, score(0.0), clip=lambda t: (float(np.clip(x0 + t * sd, lo, hi)) - x0) / sd)
    return x0 + best * sd


# ---------------------------------------------------------------------------------------------

def temperature_softening(ctx: Context, notes: list[str]) -> tuple[Outcome | None, Callable | None, list, list]:
    stable = stable_force_cuts(ctx.cases)
    temps = sorted({ctx.cases[i].temperature for i in stable})
    if len(temps) < 2:
        notes.append("temperature_softening: not tested (stable cuts with signals at one temperature only)")
        return None, None, [], []

    def fit(train, held=()):
        x, y = [], []
        for i in train:
            s = ctx.sims0.get(i)
            c = ctx.cases[i]
            if s is None or s.chatter or c.temperature <= 0:
                continue
            ratio = float(c.features.mean_force @ s.mean_force / max(s.mean_force @ s.mean_force, 1e-12))
            if ratio <= 0:
                continue
            x.append(math.log(c.temperature / ctx.t_ref))
            y.append(math.log(ratio))
        x, y = np.array(x), np.array(y)
        # the line through the reference cuts' own level (zero for the calibrated coefficients,
        # which those cuts fitted; a profiled baseline shifts every log ratio alike, which must not
        # read as softening); the cuts' mean level where none is at the reference temperature
        ref = np.abs(x) < 1e-12
        a = float(np.mean(y[ref])) if ref.any() else float(np.mean(y))
        xc, yc = (x, y - a) if ref.any() else (x - x.mean(), y - a)
        if x.size < 2 or np.sum(xc**2) <= 0:
            return None
        b = float(np.clip(-np.sum(xc * yc) / np.sum(xc**2), 0.0, 2.0))
        fit.sd = math.sqrt(np.sum((yc + b * xc) ** 2) / max(x.size - 2, 1) / np.sum(xc**2)) if x.size > 2 else 0.0
        return softened(b)

    def softened(b):
        st = ctx.base.copy()
        st.system["cutting"]["temperature_law"] = {"scale_c_per_degc": 1.0 / ctx.t_ref, "exponent_b": float(b)}
        return st, {"exponent_b": float(b), "scale_c_per_degc": 1.0 / ctx.t_ref, "reference_temperature_degc": ctx.t_ref}

    affected = [i for i, c in enumerate(ctx.cases) if abs(c.temperature - ctx.t_ref) > 1e-9]
    res = fit(stable)
    if res is None:
        return None, None, [], []
    # the mean forces give b within their scatter; the limits and chatter of the hot cuts see it too
    b = profile_scalar(ctx, lambda v: softened(v)[0], res[1]["exponent_b"], fit.sd, affected, 0.0, 2.0)
    res = softened(b)
    ll = ctx.evaluate(res[0], affected)
    return Outcome("temperature_softening", res[1], res[0], 1, ll, "mean forces against temperature"), fit, stable, affected


def edge_forces(ctx: Context, notes: list[str]):
    ref = stable_force_cuts(ctx.cases, ctx.t_ref)
    feeds = {ctx.cases[i].operation.feed_per_tooth_mm for i in ref}
    if len(feeds) < 2:
        notes.append("edge_forces: not tested (the stable cuts share one feed: edge and cutting terms "
                     "cannot be told apart)")
        return None, None, [], []

    def parameters(st):
        c = st.system["cutting"]
        return {"kte_n_per_mm": c["kte_n_per_mm"], "kre_n_per_mm": c["kre_n_per_mm"],
                "kt_n_per_mm2": c["kt_n_per_mm2"], "kr_n_per_mm2": c["kr_n_per_mm2"]}

    def fit_with(train):
        ff = fit_forces(ctx.cases, [i for i in train if i in ref], ctx.tool, edges=True)
        if ff is None:
            return None, None
        st = ctx.base.copy()
        _set_cutting(st.system, ff.K)
        return st, ff

    def fit(train, held=()):
        # a fold's fit is profiled on the fold's own cuts, as the full fit is on all of them
        st, ff = fit_with(train)
        if st is None:
            return None
        among = [i for i in range(len(ctx.cases)) if i not in held]
        st, _ = profile_coefficients(ctx.sim, ctx.cases, st, ctx.sim.run(st, among), ff, ctx.flutes, ctx.t_ref,
                                     [], what="edge_forces", among=among, both=True)
        return st, parameters(st)

    st, ff = fit_with(ref)
    if st is None:
        return None, None, [], []
    affected = list(range(len(ctx.cases)))
    # the four coefficients from mean forces leave Kt and Kr loose, which the limits of every cut
    # fix: profiled as the calibration's are, then along the other direction of (Kt, Kr) too
    st, _ = profile_coefficients(ctx.sim, ctx.cases, st, ctx.sim.run(st, affected), ff, ctx.flutes, ctx.t_ref,
                                 [], what="edge_forces", both=True)
    ll = ctx.evaluate(st, affected)
    return Outcome("edge_forces", parameters(st), st, 2, ll, f"mean forces at {len(feeds)} feeds"), fit, ref, affected


#: resolution of the fitted runout [um]
RUNOUT_TOL_UM = 0.01


def runout(ctx: Context, notes: list[str]):
    if ctx.flutes < 2:
        notes.append("runout: not tested (a single-flute cutter has no flute-to-flute runout signature)")
        return None, None, [], []
    stable = [i for i in stable_force_cuts(ctx.cases) if ctx.sims0.get(i) is not None]
    tool = ctx.base.system["tool"]
    angles = np.arange(ctx.flutes) * 2 * np.pi / ctx.flutes
    K5 = np.array([ctx.K[0], ctx.K[1], 0.0, ctx.K[2], ctx.K[3]])
    geo = {}
    for i in stable:
        c = ctx.cases[i]
        op = c.operation
        cut = spec.operation_to_si(op)
        entry, exit_ = cut.immersion_angles(tool["diameter_mm"] * 1e-3)
        geo[i] = (c.depth, cut.feed_per_tooth, entry, exit_)
    if not stable or tool.get("pitch_angles_deg") is not None:
        notes.append("runout: not tested (no stable cut with signals, or an uneven pitch)")
        return None, None, [], []
    m = ctx.flutes - 1
    if ctx.flutes == 2:
        notes.append("runout: with two flutes the radii differ by 2 rho cos(a) whatever rho and a are, so "
                     "runout_um is the runout's component along the flutes (a kept at 0)")

    def cost(rho, train):
        # a robust (Cauchy) loss of each cut's relative residual: the rigid chip model leaves out
        # the tool's deflection under the once-per-revolution force and any vibration at that
        # order, which near a cut's limit take half of it away
        tot = 0.0
        for i in train:
            d, fz, en, ex = geo[i]
            pred = runout_harmonics(angles, rho, 0.0, d, fz, en, ex, K5, ctx.flutes)[:, :m]
            meas = ctx.cases[i].features.harmonics[:, :m]
            rel = float(np.sum((meas - pred) ** 2)) / max(float(np.sum(meas**2)), 1e-12)
            tot += math.log1p(rel / HARMONIC_FLOOR**2)
        return tot

    def fit(train, held=()):
        train = [i for i in train if i in geo]
        if not train:
            return None
        grid = np.linspace(0.0, 60.0, 31)  # [um]: the bounded search's tolerance is absolute
        vals = [cost(r * 1e-6, train) for r in grid]
        k = int(np.argmin(vals))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        opt = optimize.minimize_scalar(lambda x: cost(x * 1e-6, train), bounds=(lo, hi), method="bounded",
                                       options={"xatol": RUNOUT_TOL_UM})
        r = 1e-6 * (float(opt.x) if opt.fun < vals[k] else float(grid[k]))  # the bounded search never tries its ends
        st = ctx.base.copy()
        st.system["tool"]["runout_um"] = float(r * 1e6)
        st.system["tool"]["runout_angle_deg"] = 0.0
        return st, {"runout_um": float(r * 1e6), "runout_angle_deg": 0.0}

    res = fit(stable)
    affected = list(range(len(ctx.cases)))
    ll = ctx.evaluate(res[0], affected)
    return Outcome("runout", res[1], res[0], 1, ll, "once-per-revolution harmonics"), fit, stable, affected


def _transfer_fit(ctx: Context, cuts: list[int]) -> tuple[float, float, float] | None:
    """Resonance (fn [Hz], zeta, cost) whose gain best explains recorded over simulated tooth harmonics."""
    fs, qs, ws = [], [], []
    for i in cuts:
        s = ctx.sims0.get(i)
        c = ctx.cases[i]
        if s is None or s.chatter or c.features is None or c.features.chatter:
            continue
        K = min(c.features.harmonics.shape[1], s.harmonics.shape[1])
        k = np.arange(ctx.flutes, K + 1, ctx.flutes)
        ar = c.features.harmonics[:, k - 1]
        as_ = s.harmonics[:, k - 1]
        nb = 2.0 * np.maximum(c.features.noise, s.noise)[:, None] / math.sqrt(c.samples)
        ok = (ar > 5 * nb) & (as_ > 5 * nb)
        if not ok.any():
            continue
        f = np.broadcast_to(k * c.spindle_freq, ar.shape)[ok]
        q = np.log(ar[ok] / as_[ok])
        fs.append(f)
        qs.append(q)
        ws.append(np.full(f.size, 1.0 / f.size))  # one vote per cut
    if not fs:
        return None
    f, q, w = np.concatenate(fs), np.concatenate(qs), np.concatenate(ws)
    top = min(12000.0, 0.45 * ctx.cases[cuts[0]].sample_rate)

    def cost(fn, z):
        r = f / fn
        g = -np.log(np.abs(1 - r**2 + 2j * z * r))
        return float(np.sum(w * np.minimum((q - g) ** 2, 1.0)))

    best = (float("nan"), float("nan"), float(np.sum(w * np.minimum(q**2, 1.0))))
    for fn in np.geomspace(150.0, top, 140):
        for z in np.geomspace(0.01, 0.6, 16):
            c = cost(fn, z)
            if c < best[2]:
                best = (float(fn), float(z), c)
    if not np.isfinite(best[0]):
        return None
    # the grid steps 3 % in fn and 31 % in zeta: polished in (log fn, log zeta) within the grid
    lo, hi = np.log([150.0, 0.01]), np.log([top, 0.6])
    res = optimize.minimize(lambda p: cost(*np.exp(np.clip(p, lo, hi))), np.log(best[:2]), method="Nelder-Mead",
                            options={"initial_simplex": np.log(best[:2]) + np.array([[0, 0], [0.03, 0], [0, 0.27]]),
                                     "xatol": 1e-4, "fatol": 1e-9})
    if res.fun < best[2]:
        fn, z = np.exp(np.clip(res.x, lo, hi))
        best = (float(fn), float(z), float(res.fun))
    return best


def reprofiled(ctx: Context, st: State, held, what: str) -> State:
    """``st`` with Kt and Kr profiled again from the calibration's fit, the effect in place, on
    every cut but ``held``: the baseline's profile moved them to explain what the cuts show,
    the effect's part of it included (a sensor resonance lifts the recorded ratio of every cut
    near its frequency, and the baseline can only move its limits for it)."""
    if ctx.ff is None:
        return st
    start = st.copy()
    _set_cutting(start.system, ctx.ff.K)
    among = [i for i in range(len(ctx.cases)) if i not in held]
    out, _ = profile_coefficients(ctx.sim, ctx.cases, start, ctx.sim.run(start, among), ctx.ff, ctx.flutes,
                                  ctx.t_ref, [], what=what, among=among)
    return out


def sensor_dynamics(ctx: Context, notes: list[str]):
    pool = [i for i in stable_force_cuts(ctx.cases)]
    if not pool:
        notes.append("sensor_dynamics: not tested (no stable cut with signals)")
        return None, None, [], []

    def fit(train, held=()):
        r = _transfer_fit(ctx, train)
        if r is None:
            return None
        st = ctx.base.copy()
        st.sensor = {"frequency_hz": r[0], "damping_ratio": r[1]}
        return reprofiled(ctx, st, held, "sensor_dynamics"), {"frequency_hz": r[0], "damping_ratio": r[1]}

    res = fit(pool)
    if res is None:
        return None, None, [], []
    affected = [i for i, c in enumerate(ctx.cases) if c.features is not None]
    ll = ctx.evaluate(res[0], affected)
    return Outcome("sensor_dynamics", res[1], res[0], 2, ll, "tooth harmonics of every fixture"), fit, pool, affected


# ---------------------------------------------------------------------------------------------
# effects on stability: steered by simulating the most informative cuts

def informative(ctx: Context, pool: list[int], limit: int = STEER_CUTS) -> list[int]:
    """The cuts of ``pool`` that say most about a limit: those the baseline mislabels, and those
    either side of a recorded label change along a depth ladder."""
    score = {}
    ladders: dict[tuple, list[int]] = {}
    for i in pool:
        c = ctx.cases[i]
        op = c.operation
        ladders.setdefault((c.variant, c.rpm, c.temperature, op.feed_per_tooth_mm, op.radial_depth_mm, op.milling),
                           []).append(i)
        s = ctx.sims0.get(i)
        score[i] = 0.0
        if s is not None and c.label is not None and s.label != c.label:
            score[i] += 3.0
        if s is not None and c.label == "chatter" and s.chatter and \
                frequency_residual(c.chatter_freq, s.chatter_freq, ctx.flutes * c.spindle_freq) > 3 * FREQ_SIGMA:
            score[i] += 2.0
    for lad in ladders.values():
        lad.sort(key=lambda i: ctx.cases[i].depth)
        for a, b in zip(lad, lad[1:]):
            if ctx.cases[a].label != ctx.cases[b].label:
                score[a] += 1.5
                score[b] += 1.5

    def closeness(i):
        s = ctx.sims0.get(i)
        return 0.0 if s is None else -abs(math.log(max(s.ratio, 1e-6) / CHATTER_THRESHOLD))

    ranked = sorted(pool, key=lambda i: (score[i], closeness(i)), reverse=True)
    return [i for i in ranked if score[i] > 0][:limit] or ranked[:min(limit, 2)]


def grid_search(ctx: Context, effect: str, states: list[tuple[State, dict]], steer: list[int],
                affected: list[int], n_params: int, seed: str,
                refine: Callable[[dict, int], list[tuple[State, dict]]] | None = None,
                rounds: int = 2, extra: Callable[[dict], np.ndarray] | None = None) -> Outcome | None:
    """Fit by simulating the steering cuts for every candidate; the best is then simulated on every
    cut it may change; the held-out log-likelihood picks, for each steering cut left out, the best
    candidate on the others (leave-one-out: every candidate has been simulated on every steering
    cut, so it costs no simulation, and a few decisive cuts are never left out together).

    ``extra(params)``: log-likelihood gains over the baseline of observations other than the cuts
    (one per observation), added to the cuts' in the choice and held out one by one like them."""
    if not states or not steer:
        return None
    mats = [ctx.evaluate(st, steer)[steer] for st, _ in states]
    states = list(states)

    def extras():
        return np.array([extra(p) for _, p in states]) if extra is not None else np.zeros((len(states), 0))

    for level in range(rounds if refine is not None else 0):
        best = int(np.argmax(np.array([m.sum() for m in mats]) + extras().sum(axis=1)))
        more = refine(states[best][1], level)
        states += more
        mats += [ctx.evaluate(st, steer)[steer] for st, _ in more]
    M, E = np.array(mats), extras()
    total = M.sum(axis=1) + E.sum(axis=1)
    best = int(np.argmax(total))
    st, params = states[best]
    ll = ctx.evaluate(st, affected)
    cv = ll.copy()
    # only the steering cuts chose the candidate: every other cut is held out of the fit already
    labels = ctx.labels(ctx.sims0)
    labels.update(ctx.labels(ctx.sim.run(st, affected)))
    pos = {i: j for j, i in enumerate(steer)}
    for i in steer:
        b = int(np.argmax(total - M[:, pos[i]])) if len(steer) > 1 or E.shape[1] else best
        cv[i] = M[b, pos[i]]
        labels.update(ctx.labels(ctx.sim.run(states[b][0], [i])))
    out = Outcome(effect, params, st, n_params, ll, seed)
    out.cv_ll = cv
    out.cv_labels = labels
    out.n_extra = E.shape[1]
    out.extra_gain = float(E[best].sum())
    out.extra_cv_gain = float(sum(E[int(np.argmax(total - E[:, j])), j] for j in range(E.shape[1])))
    return out


def _modes(state: State) -> list[dict]:
    return state.system["machine"]["modes"]


def _vector(direction) -> np.ndarray:
    if isinstance(direction, str):
        v = np.zeros(3)
        v["xyz".index(direction)] = 1.0
        return v
    return np.asarray(direction, dtype=float)


#: a mode turned by less than this shows in the other direct FRF below the modal fit's noise
#: floor (tan^2 = 3 % of its peak), so FRFs that show every mode on one axis allow this much [deg]
FRF_HIDDEN_TURN = math.degrees(math.atan(math.sqrt(0.03)))


def _axis(direction) -> str | None:
    v = _vector(direction)
    for k, name in enumerate("xyz"):
        if abs(abs(v[k]) - np.linalg.norm(v)) < 1e-9:
            return name
    return None


def overlapping_pairs(modes: list[dict]) -> list[tuple[int, int]]:
    """(x mode, y mode) index pairs whose frequencies lie closer than the sum of their half-power
    half-widths (zeta f each), nearest first: one peak per direct FRF to a modal fit, which cannot
    tell whether the two are one mode per axis or two turned modes each seen in both."""
    xs = [i for i, m in enumerate(modes) if _axis(m["direction"]) == "x"]
    ys = [j for j, m in enumerate(modes) if _axis(m["direction"]) == "y"]
    cands = []
    for i in xs:
        for j in ys:
            a, b = modes[i], modes[j]
            gap = abs(a["frequency_hz"] - b["frequency_hz"])
            if gap < a["damping_ratio"] * a["frequency_hz"] + b["damping_ratio"] * b["frequency_hz"]:
                cands.append((gap, i, j))
    out, used = [], set()
    for _, i, j in sorted(cands):
        if i not in used and j not in used:
            out.append((i, j))
            used |= {i, j}
    return out


def turned_modes(modes: list[dict], theta_deg: float) -> list[dict]:
    """The machine modes turned by ``theta_deg`` about z, each keeping the direct FRF it was fitted
    to: a mode alone at its frequency keeps its compliance on its axis (k cos^2 theta, as its
    peak there); an x and a y mode of :func:`overlapping_pairs` become two orthogonal modes of the
    turned frame, each seen in both FRFs, whose stiffnesses reproduce both peaks:
    c^2 / kA + s^2 / kB = 1 / kx and s^2 / kA + c^2 / kB = 1 / ky (c, s of theta; the pair is
    treated as single modes where theta is near 45 deg or the solution is not positive)."""
    t = math.radians(theta_deg)
    c2, s2 = math.cos(t) ** 2, math.sin(t) ** 2
    R = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])
    stiff = {i: m["stiffness_n_per_m"] * c2 for i, m in enumerate(modes)}
    det = c2 - s2  # c^4 - s^4
    for i, j in overlapping_pairs(modes):
        if det < 0.1:
            continue
        cx, cy = 1.0 / modes[i]["stiffness_n_per_m"], 1.0 / modes[j]["stiffness_n_per_m"]
        a, b = (c2 * cx - s2 * cy) / det, (c2 * cy - s2 * cx) / det
        if a > 0 and b > 0:
            stiff[i], stiff[j] = 1.0 / a, 1.0 / b
    out = []
    for i, m in enumerate(modes):
        v = R @ _vector(m["direction"])
        out.append({**m, "direction": [float(x) for x in v / np.linalg.norm(v)],
                    "stiffness_n_per_m": float(stiff[i])})
    return out


#: standard deviation of a mode's turn read off its two direct FRFs [deg] (a weak copy's
#: peak to a few percent: d tan^2 a / tan^2 a = 2 da / (sin a cos a), about 1 deg at 30 deg)
FRF_TURN_SD = 2.0


def frf_turn_gain(theta_deg: float, frf_turns: list[float]) -> np.ndarray:
    """Log-likelihood gain over the untouched machine of each turn the FRFs show [deg], given all
    modes turned by ``theta_deg``: one observation per mode (its weak copy's size), Gaussian with
    :data:`FRF_TURN_SD` and capped at :data:`~.simulated.CAP` standard deviations like a cut's terms.
    The sign of a turn is not seen in xx and yy."""
    a = np.asarray(frf_turns, dtype=float)

    def ll(t):
        return -0.5 * np.minimum(((abs(t) - a) / FRF_TURN_SD) ** 2, CAP**2)

    return ll(theta_deg) - ll(0.0)


def frf_evidence(frf_angles: list[tuple[float, float]], nominal_modes: list[dict],
                 notes: list[str]) -> list[float]:
    """The turns [deg] the FRFs show that the nominal model does not have: a mode seen in both
    direct FRFs where the nominal model's mode nearest in frequency (within 10 %) lies on an axis,
    or where it has none."""
    out = []
    for f, a in frf_angles:
        near = [m for m in nominal_modes if abs(m["frequency_hz"] - f) <= 0.1 * f]
        m = min(near, key=lambda m: abs(m["frequency_hz"] - f)) if near else None
        if m is not None and _axis(m["direction"]) is None:
            notes.append(f"cross_coupling: the {f:.1f} Hz mode is turned in the nominal model too; "
                         "its FRFs are no evidence of a turn it lacks")
            continue
        out.append(float(a))
    return out


def cross_coupling(ctx: Context, notes: list[str], frf_angles: list[tuple[float, float]] = (),
                   have_frfs: bool = False, nominal_modes: list[dict] = ()):
    """A turn of the machine modes' directions, steered by the cuts' limits and chatter frequencies,
    and where the FRFs show modes in both direct FRFs (``frf_angles``: frequency [Hz], |turn|
    [deg]), by those too: a turn the nominal model lacks is then measured by the FRFs (its size)
    as well as by the cuts (its sign, and its size again)."""
    modes = _modes(ctx.base)
    if not modes:
        notes.append("cross_coupling: not tested (no machine modes)")
        return None
    labelled = [i for i, c in enumerate(ctx.cases) if c.label is not None]

    def rotated(theta_deg):
        st = ctx.base.copy()
        st.system["machine"]["modes"] = turned_modes(_modes(st), theta_deg)
        return st, {"rotation_deg": float(theta_deg)}

    steer = informative(ctx, labelled, STEER_CUTS + 2)
    turns = frf_evidence(list(frf_angles), list(nominal_modes), notes)
    extra = None
    if frf_angles:  # the FRFs give the angle's size, the cuts its sign
        grid = sorted({round(s * a, 3) for _, a in frf_angles for s in (-1.0, 1.0)})
        refine = lambda p, lev: [rotated(p["rotation_deg"] + d / 2**lev) for d in (-2.5, 2.5)]  # noqa: E731
        if turns:
            extra = lambda p: frf_turn_gain(p["rotation_deg"], turns)  # noqa: E731
    elif have_frfs:
        # a turn shows in both direct FRFs; where they show every mode on one axis, only a turn
        # they cannot see is left
        h = FRF_HIDDEN_TURN
        grid = [-h, -h / 2, h / 2, h]
        refine = None
        notes.append(f"cross_coupling: the FRFs show every mode on one axis, so only turns below {h:.0f} deg "
                     "(invisible in them) are tried")
    else:
        grid = [-40.0, -30.0, -20.0, -10.0, 10.0, 20.0, 30.0, 40.0]
        refine = lambda p, lev: [rotated(p["rotation_deg"] + d / 2**lev) for d in (-5.0, 5.0)]  # noqa: E731
    states = [rotated(t) for t in grid]
    o = grid_search(ctx, "cross_coupling", states, steer, labelled, 1, "limits and chatter frequencies "
                    "of every fixture" + (f" and {len(turns)} turned mode(s) of the FRFs" if turns else ""),
                    refine, extra=extra)
    if o is not None and turns:
        notes.append("cross_coupling: the FRFs show modes turned " + ", ".join(f"{a:.1f}" for a in turns)
                     + f" deg from the nominal model's axes; a turn of {o.parameters['rotation_deg']:.1f} deg "
                     f"(its sign from the cuts) gains {o.extra_gain:.1f} in their log-likelihood")
        if o.n_extra < 2:
            # one mode's turn is predicted by none but itself: nothing of the FRFs is held out
            o.extra_cv_gain = 0.0
    return o


def process_damping(ctx: Context, notes: list[str]):
    labelled = [i for i, c in enumerate(ctx.cases) if c.label is not None]
    rpms = sorted({ctx.cases[i].rpm for i in labelled})
    if len(rpms) < 2:
        notes.append("process_damping: not tested (one spindle speed: no speed dependence to see)")
        return None
    split = math.sqrt(rpms[0] * rpms[-1])
    low = [i for i in labelled if ctx.cases[i].rpm < split]
    if not low:
        return None
    if not any(ctx.cases[i].label == "chatter" for i in low):
        notes.append(f"process_damping: no cut below {split:.0f} rpm chatters, so the cuts bound C from below "
                     "only: a larger C fits them about as well as the one fitted")

    def damped(C):
        st = ctx.base.copy()
        st.system["cutting"]["process_damping"] = {"coefficient_n_per_m": float(C)}
        return st, {"coefficient_n_per_m": float(C)}

    steer = informative(ctx, low, STEER_CUTS)
    states = [damped(C) for C in np.geomspace(2e3, 5e5, 6)]
    refine = lambda p, lev: [damped(p["coefficient_n_per_m"] * f ** (1 / 2**lev)) for f in (0.5, 2.0)]  # noqa: E731
    return grid_search(ctx, "process_damping", states, steer, labelled, 1,
                       f"limits of the low speed band (below {split:.0f} rpm)", refine, rounds=PD_ROUNDS)


#: halvings of the process-damping coefficient's step (x2, x1.41, ... x1.04 after five)
PD_ROUNDS = 5

#: damping ratios a workpiece mode is started from [-] (thin walls and bars: lightly damped)
START_DAMPING = (0.01, 0.02, 0.04)
#: natural frequencies are started at most this far below (or above) the chatter frequency [-]
START_SHIFT = (0.8, 1.25)


def average_directional(entry: float, exit_: float, kr: float) -> tuple[float, float]:
    """Averaged directional factors (alpha_xx, alpha_yy) of the zero-order solution (Altintas):
    x along the feed, y normal to it, angles [rad] clockwise from +y, ``kr`` = Kr / Kt."""
    def axx(p):
        return 0.5 * (math.cos(2 * p) - 2 * kr * p + kr * math.sin(2 * p))

    def ayy(p):
        return 0.5 * (-math.cos(2 * p) - 2 * kr * p - kr * math.sin(2 * p))

    return axx(exit_) - axx(entry), ayy(exit_) - ayy(entry)


def hopf_ratio(chatter_hz: float, tooth_hz: float, zeta: float) -> float:
    """Chatter over natural frequency r of a single mode on the recorded lobe: the phase of the
    regeneration (omega_c T = eps + 2 pi j) fixes the mode's phase, cot(eps / 2) = 2 zeta r / (1 - r^2).
    Independent of which tooth-frequency alias of the chatter was recorded."""
    eps = 2 * math.pi * (chatter_hz / tooth_hz % 1.0)
    t = math.tan(eps / 2)
    if abs(t) < 1e-12:
        return float("inf")
    c = 1.0 / t
    # the positive root of c r^2 + 2 zeta r - c = 0
    return float((-zeta + math.copysign(math.sqrt(zeta**2 + c**2), c)) / c)


def ladder(ctx: Context, i: int) -> list[int]:
    """The labelled cuts on the depth ladder of cut ``i``: same workpiece, speed, temperature,
    feed, radial depth and direction of milling."""
    c = ctx.cases[i]
    op = c.operation
    return [j for j, k in enumerate(ctx.cases)
            if k.variant == c.variant and k.rpm == c.rpm and k.temperature == c.temperature and k.label
            and (k.operation.feed_per_tooth_mm, k.operation.radial_depth_mm, k.operation.milling)
            == (op.feed_per_tooth_mm, op.radial_depth_mm, op.milling)]


def ladder_limit(ctx: Context, i: int) -> float:
    """Limit depth [m] on the depth ladder of chatter cut ``i``: midway between its deepest stable
    and shallowest chatter cut (the chatter depth when no stable cut lies below)."""
    c = ctx.cases[i]
    same = ladder(ctx, i)
    stable = [ctx.cases[j].depth for j in same if ctx.cases[j].label == "stable" and ctx.cases[j].depth < c.depth]
    chatter = [ctx.cases[j].depth for j in same if ctx.cases[j].label == "chatter"]
    top = min(chatter) if chatter else c.depth
    below = [d for d in stable if d < top]
    return 0.5 * (max(below) + top) if below else top


def mode_starts(ctx: Context, i: int) -> list[tuple[float, float, float, str]]:
    """Start points (fn [Hz], k [N/m], zeta, direction) of a workpiece mode that would chatter as
    cut ``i`` did, from the zero-order solution of one mode in the feed/normal frame.

    Two readings of the cut, for each damping ratio of :data:`START_DAMPING` and each direction
    whose directional factor lets the mode chatter: the phase relation of the recorded chatter
    frequency at the cut's speed (fn = fc / r, k from a_lim = 2 pi / (N Kt alpha Re G(fc))), and the
    lobe's bottom (fn = fc / (1 + zeta), |Re G|min = 1 / (4 k zeta (1 + zeta))) with the ladder's
    limit depth. The first is exact for one mode of the zero-order model, the second holds where
    the phase is uncertain (low speeds, coarse frequency resolution).

    The recorded frequency is the largest member of the chatter comb fc + j f_tooth that an
    interrupted cut puts in the forces, not always the one the mode vibrates at: where the comb is
    dense (f_tooth below :data:`~.simulated.COMB_SPAN` of fc), its neighbours j = -1, +1 are read
    as well."""
    c = ctx.cases[i]
    tooth = ctx.flutes * c.rpm / 60.0
    f_rec = float(c.chatter_freq)
    members = [f_rec] + ([f_rec - tooth, f_rec + tooth] if tooth < COMB_SPAN * f_rec else [])
    return [s for fc in members for s in _mode_starts_at(ctx, i, fc)]


def _mode_starts_at(ctx: Context, i: int, fc: float) -> list[tuple[float, float, float, str]]:
    """:func:`mode_starts` for a mode vibrating at ``fc`` [Hz] in cut ``i``."""
    c = ctx.cases[i]
    op = c.operation
    cut = spec.operation_to_si(op)
    entry, exit_ = cut.immersion_angles(ctx.tool.diameter_mm * 1e-3)
    kt, kr = float(ctx.K[0]), float(ctx.K[1]) / float(ctx.K[0])
    alphas = dict(zip("xy", average_directional(entry, exit_, kr)))
    a_lim = ladder_limit(ctx, i)
    tooth = ctx.flutes * c.rpm / 60.0
    gain = a_lim * ctx.flutes * kt / (2 * math.pi)  # k = gain * alpha * k Re G
    out = []
    for z in START_DAMPING:
        r_hopf = hopf_ratio(fc, tooth, z)
        for r in (r_hopf, 1.0 + z):
            if not START_SHIFT[0] < r < START_SHIFT[1]:
                continue
            kre = (1 - r**2) / ((1 - r**2) ** 2 + (2 * z * r) ** 2)  # k Re G at the chatter frequency
            for d, a in alphas.items():
                k = gain * a * kre
                if k > 0:  # the direction's factor must let this side of the mode chatter
                    out.append((fc / r, k, z, d))
    return out


def workpiece_modes(ctx: Context, notes: list[str]) -> list[Outcome]:
    variants = sorted({c.variant for c in ctx.cases})
    out = []
    if len(variants) < 2:
        notes.append("workpiece_mode: not tested against a second fixture (one workpiece only); "
                     "a mode on it is judged against the machine alone")
    kref = float(np.median([m["stiffness_n_per_m"] for m in _modes(ctx.base)])) if _modes(ctx.base) else 1e7
    for v in variants:
        idx = [i for i, c in enumerate(ctx.cases) if c.variant == v]
        if len(idx) < 3:
            continue
        machine_f = np.array([m["frequency_hz"] for m in _modes(ctx.base)] or [np.inf])

        def away(f):  # relative distance to the nearest machine mode
            return float(np.min(np.abs(f - machine_f) / machine_f))

        seeds = []
        for i in idx:  # recorded chatter the baseline does not reproduce
            c, s = ctx.cases[i], ctx.sims0.get(i)
            if c.label == "chatter" and np.isfinite(c.chatter_freq) and (
                    s is None or not s.chatter
                    or frequency_residual(c.chatter_freq, s.chatter_freq, ctx.flutes * c.spindle_freq) > 0.05):
                seeds.append(("chatter", float(c.chatter_freq), i))
        # a workpiece mode chatters near its own frequency: the unexplained chatter farthest from
        # every machine mode first
        # (near a machine mode, chatter is the machine's: a mode there is not told from it)
        seeds = sorted((kf for kf in seeds if away(kf[1]) > WORKPIECE_AWAY), key=lambda kf: -away(kf[1]))
        tr = _transfer_fit(ctx, [i for i in idx if ctx.cases[i].features is not None])
        if tr is not None and away(tr[0]) > WORKPIECE_AWAY:
            seeds.append(("harmonics", tr[0], None))
        unique = []
        for kind, f, i in seeds:
            if all(abs(f - g) > 0.05 * g for _, g, _ in unique):
                unique.append((kind, f, i))
        for kind, fn, i in unique[:2]:
            starts = mode_starts(ctx, i) if i is not None else []
            log.info("workpiece-mode starts", extra={"workpiece": v, "seed_hz": fn, "starts": [
                (round(f, 1), float(f"{k:.3g}"), z, d) for f, k, z, d in starts]})
            o = _workpiece_search(ctx, v, idx, kind, fn, kref, starts, i)
            if o is not None:
                out.append(o)
    return out


def _workpiece_search(ctx: Context, v: str, idx: list[int], kind: str, fn: float, kref: float,
                      starts: list[tuple[float, float, float, str]] = (), seed_cut: int | None = None
                      ) -> Outcome | None:
    """Fit a mode on the cuts of workpiece ``v`` from a frequency seed ``fn`` [Hz]: from the
    physical ``starts`` (see :func:`mode_starts`) where a chatter cut ``seed_cut`` gives them, else
    from a grid of stiffnesses at ``fn``, then refined on the simulated steering cuts. The seed
    cut's whole depth ladder steers too: its deeper cuts, which chatter on the machine, bound how
    strong the mode may be."""
    def mode(f, k, z, d, v=v):
        st = ctx.base.copy()
        st.variant_modes[v] = [{"frequency_hz": float(f), "stiffness_n_per_m": float(k),
                                "damping_ratio": float(z), "direction": d}]
        return st, {"frequency_hz": float(f), "stiffness_n_per_m": float(k), "damping_ratio": float(z),
                    "direction": d, "workpiece": v}

    steer = informative(ctx, idx, STEER_CUTS)
    # add the stable cuts whose harmonics the baseline misses most
    chi = []
    for i in idx:
        s = ctx.sims0.get(i)
        c = ctx.cases[i]
        if s is not None and c.features is not None and not c.features.chatter and not s.chatter:
            chi.append((harmonic_chi2(c, s, ctx.flutes), i))
    for _, i in sorted(chi, reverse=True)[:2]:
        if i not in steer:
            steer.append(i)
    if seed_cut is not None:
        steer += [i for i in ladder(ctx, seed_cut) if i not in steer]
    if starts:
        states = [mode(f, k, z, d) for f, k, z, d in starts]
    else:
        states = [mode(fn, k * kref, 0.02, d) for d in ("x", "y") for k in (0.1, 0.3, 1.0, 3.0)]

    if kind == "chatter":
        # a mode chatters a little above its natural frequency; physical starts already sit below
        # the chatter, so they are moved either way. The steps narrow: a ladder's limit is a cliff
        # in the mode's strength. "ridge" moves along the limit's k zeta ridge.
        steps = [("k", (0.55, 1.8)), ("f", (0.98, 1.02) if starts else (0.97, 0.94)), ("k", (0.8, 1.25)),
                 ("f", (0.99, 1.01) if starts else (0.985, 1.015)), ("ridge", (0.6, 1.6)), ("k", (0.9, 1.1))]
    else:
        steps = [("k", (0.55, 1.8)), ("z", None)]

    def refine(p, level):
        f, k, z, d = p["frequency_hz"], p["stiffness_n_per_m"], p["damping_ratio"], p["direction"]
        what, gains = steps[level]
        if what == "k":
            return [mode(f, k * g, z, d) for g in gains]
        if what == "f":
            return [mode(f * g, k, z, d) for g in gains]
        if what == "ridge":
            return [mode(f, k / g, z * g, d) for g in gains]
        return [mode(f, k, zz, d) for zz in (0.01, 0.04)]

    o = grid_search(ctx, "workpiece_mode", states, steer, idx, 3,
                    f"{'chatter' if kind == 'chatter' else 'harmonics'} at {fn:.0f} Hz on {v}", refine,
                    rounds=len(steps))
    if o is not None and len(idx) < len(ctx.cases):
        o.n_cuts = len(idx)
    return o
