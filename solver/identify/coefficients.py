"""Cutting coefficients from the mean forces of stable cuts (Altintas' mechanistic method) and the
temperature law of the seed paper.

Altintas (*Manufacturing Automation*, 2nd ed., 2012, section 2.4, eqs. 2.42-2.43 and 2.47) shows
that, for the linear law F_t = K_tc a h + K_te a (likewise r and a) with h = c sin φ, the forces
averaged over one revolution are linear in the feed per tooth c. He fits a line F̄_q = F̄_qc c + F̄_qe
per component over several feeds (slotting) and reads the six coefficients off slopes and
intercepts. Here the same relation is written for any immersion as a linear system in the six
coefficients and solved by least squares over every stable cut, components and depths together,
which reduces to Altintas' formulas for slots and gives 95 % intervals from the residual scatter.

Sign convention: the recorded forces are those on the workpiece (campaign.md: the dynamometer under
it), the opposite of the forces on the tool, which are (Altintas; the same convention as the
time-domain simulator, :mod:`solver.kernels.simulate`)::

    F_x,tool = -F_t cos φ - F_r sin φ,   F_y,tool = F_t sin φ - F_r cos φ,   F_z,tool = -F_a

with φ measured clockwise from +y, x the feed direction: a positive K_a pushes the workpiece
along +z. A campaign recorded on the dynamometer and a simulation of the same cut therefore give
the same signs, and coefficients identified from either feed back into the other unchanged.

The temperature law is eq. (9) of the seed paper, K(T) = K_std (c T)^(-b), applied to every
coefficient alike. Only K_std c^(-b) and b are identifiable from forces (c and K_std trade off
exactly), so c is fixed to 1 / T_ref, making K_std the coefficient at the reference temperature
T_ref (the coldest cut).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from ..errors import InvalidInputError

#: fewest spindle speeds for intervals clustered by speed (:func:`cluster_covariance`)
MIN_CLUSTERS = 3

#: relative accuracy (one standard deviation) of the linear force law for the mean force of a
#: stable cut, common to all cuts alike: what no number of cuts averages away. A mean force
#: from another simulator's discretisation, or a real cut's size and speed effects, departs from
#: the law by a few tenths of a percent to a percent; the coefficients' 95 % intervals carry it
LAW_RELATIVE_ERROR = 0.01

#: names of the six coefficients, in the order of every coefficient vector here
COEFFICIENTS = ("K_t", "K_r", "K_a", "K_te", "K_re", "K_ae")


@dataclass(frozen=True)
class MeanForceSample:
    """Mean forces of one stable cut with its geometry (SI).

    Parameters
    ----------
    cut_id : str
    flutes : int
    axial_depth : float
        [m].
    feed_per_tooth : float
        [m].
    entry, exit : float
        Immersion angles, clockwise from +y [rad].
    temperature : float
        Workpiece temperature [degC].
    force : ndarray, shape (3,)
        Mean Fx, Fy, Fz on the workpiece [N]; NaN where the channel was not recorded.
    spindle_speed : float
        [rpm]; NaN where unknown. Cuts at one speed share a cluster in the intervals
        (:func:`cluster_covariance`).
    zeroed : bool or None
        Whether the recording's zero was read off it (:mod:`solver.identify.baseline`) or it keeps
        its amplifier's offset; None: not known. Where the cuts hold :data:`MIN_KIND_CUTS` or more
        of each, each kind has its own scale in the fit.
    """

    cut_id: str
    flutes: int
    axial_depth: float
    feed_per_tooth: float
    entry: float
    exit: float
    temperature: float
    force: np.ndarray
    spindle_speed: float = float("nan")
    zeroed: bool | None = None


@dataclass(frozen=True)
class CuttingCoefficients:
    """Fitted coefficients of the linear law.

    Parameters
    ----------
    values : ndarray, shape (6,)
        K_t, K_r, K_a [N/m²] and K_te, K_re, K_ae [N/m] (at the reference temperature when a
        temperature law was fitted). NaN for a coefficient no recorded channel determines.
    intervals : ndarray, shape (6, 2)
        95 % confidence intervals [same units].
    identified : ndarray of bool, shape (6,)
        Which coefficients the data determine (K_a, K_ae need Fz).
    residual_rms : float
        RMS of the mean-force residuals [N].
    cuts : int
        Cuts used.
    dof : int
        Degrees of freedom of the residual.
    covariance : ndarray, shape (6, 6), optional
        Covariance of ``values`` [SI units squared]; zero rows and columns for coefficients held
        fixed (edge terms the campaign does not identify) and NaN for undetermined ones. Given by
        :func:`fit_cutting_coefficients_tested`.
    edge_test : EdgeTest, optional
        The nested-model test that decided whether edge terms were fitted.
    noise : ndarray, shape (3,), optional
        Scatter of one cut's mean force per channel Fx, Fy, Fz [N] (robust residual scale, or the
        scatter of repeated cuts where larger); NaN for a channel not recorded.
    cut_ids : tuple of str
        Cuts used.
    """

    values: np.ndarray
    intervals: np.ndarray
    identified: np.ndarray
    residual_rms: float
    cuts: int
    dof: int
    covariance: np.ndarray | None = None
    edge_test: "EdgeTest | None" = None
    noise: np.ndarray | None = None
    cut_ids: tuple[str, ...] = ()

    def get(self, name: str) -> float:
        """Value of one coefficient by name (``"K_t"``...)."""
        return float(self.values[COEFFICIENTS.index(name)])


#: level of the nested-model test below which a campaign identifies edge terms
EDGE_TEST_ALPHA = 0.01
#: Huber's tuning constant (95 % efficiency under Gaussian noise)
HUBER_C = 1.345


@dataclass(frozen=True)
class EdgeTest:
    """Nested-model F-test of edge terms on the mean forces: cutting terms alone against
    cutting plus edge terms.

    Parameters
    ----------
    identified : bool
        Whether the campaign identifies edge terms (``p_value < alpha``); if not, they are held at
        zero.
    f_statistic : float
        ``((RSS_0 - RSS_1) / q) / (RSS_1 / (n - p_1))`` with the robust weights of the larger model.
    p_value : float
        Upper tail of F(q, n - p_1) at ``f_statistic``; NaN when the test cannot be made.
    dof : tuple of int
        ``(q, n - p_1)``: edge terms tested and residual degrees of freedom.
    alpha : float
        Level of the test.
    note : str
        The decision in words.
    """

    identified: bool
    f_statistic: float
    p_value: float
    dof: tuple[int, int]
    alpha: float
    note: str


@dataclass(frozen=True)
class TemperatureLawFit:
    """Seed paper eq. (9) fitted to cuts at several temperatures.

    Parameters
    ----------
    exponent_b : float
        b [-].
    scale_c : float
        c = 1 / T_ref [1/degC].
    reference_temperature : float
        T_ref [degC]; the coefficients are K_std = K(T_ref).
    b_interval : tuple of float
        95 % interval of b.
    coefficients : CuttingCoefficients
        K_std with intervals.
    temperatures : ndarray
        Distinct temperatures of the cuts used [degC].
    """

    exponent_b: float
    scale_c: float
    reference_temperature: float
    b_interval: tuple[float, float]
    coefficients: CuttingCoefficients
    temperatures: np.ndarray


def mean_force_design(flutes: int, axial_depth: float, feed: float, entry: float, exit_: float) -> np.ndarray:
    """Matrix D (3 x 6) with mean workpiece force [Fx, Fy, Fz] = D @ [K_t, K_r, K_a, K_te, K_re, K_ae].

    Parameters
    ----------
    flutes : int
    axial_depth : float
        [m].
    feed : float
        Feed per tooth [m].
    entry, exit_ : float
        Immersion angles [rad].

    Returns
    -------
    ndarray, shape (3, 6)
        [N per unit coefficient].

    Notes
    -----
    Altintas (2012) eqs. (2.42)-(2.43) integrated from entry to exit, times -1 for the workpiece
    (with F_z,tool = -F_a, the simulator's convention).
    """
    k = flutes * axial_depth / (2 * np.pi)

    def at(p):
        c2, s2 = np.cos(2 * p), np.sin(2 * p)
        return np.array([
            [feed * c2 / 4, -feed * (2 * p - s2) / 4, 0.0, -np.sin(p), np.cos(p), 0.0],
            [feed * (2 * p - s2) / 4, feed * c2 / 4, 0.0, -np.cos(p), -np.sin(p), 0.0],
            [0.0, 0.0, feed * np.cos(p), 0.0, 0.0, -p],
        ])

    return -k * (at(exit_) - at(entry))


def rigid_cut_forces(
    t: np.ndarray,
    spindle_freq: float,
    flutes: int,
    axial_depth: float,
    feed: float,
    entry: float,
    exit_: float,
    coefficients: np.ndarray,
) -> np.ndarray:
    """Instantaneous workpiece forces of a rigid cut (no vibration), straight flutes, uniform pitch.

    Parameters
    ----------
    t : ndarray
        Times [s].
    spindle_freq : float
        [Hz].
    flutes : int
    axial_depth, feed : float
        [m].
    entry, exit_ : float
        Immersion angles [rad].
    coefficients : ndarray, shape (6,)
        K_t, K_r, K_a [N/m²], K_te, K_re, K_ae [N/m].

    Returns
    -------
    ndarray, shape (3, len(t))
        Fx, Fy, Fz on the workpiece [N].
    """
    Kt, Kr, Ka, Kte, Kre, Kae = coefficients
    out = np.zeros((3, t.size))
    for j in range(flutes):
        phi = np.mod(2 * np.pi * spindle_freq * t + 2 * np.pi * j / flutes, 2 * np.pi)
        on = (phi >= entry) & (phi <= exit_)
        h = feed * np.sin(phi)
        ft = (Kt * h + Kte) * axial_depth * on
        fr = (Kr * h + Kre) * axial_depth * on
        fa = (Ka * h + Kae) * axial_depth * on
        out[0] -= -ft * np.cos(phi) - fr * np.sin(phi)
        out[1] -= ft * np.sin(phi) - fr * np.cos(phi)
        out[2] += fa  # F_z,tool = -F_a
    return out


def _assemble(samples: list[MeanForceSample], factor: np.ndarray | None = None):
    rows, ys = [], []
    for i, s in enumerate(samples):
        D = mean_force_design(s.flutes, s.axial_depth, s.feed_per_tooth, s.entry, s.exit)
        if factor is not None:
            D = D * factor[i]
        for q in range(3):
            if np.isfinite(s.force[q]):
                rows.append(D[q])
                ys.append(s.force[q])
    return np.array(rows).reshape(-1, 6), np.array(ys)


def _row_clusters(samples: list[MeanForceSample]) -> np.ndarray | None:
    """Cluster of every row of :func:`_assemble`: the cut's spindle speed; None where a speed is
    unknown or the cuts hold fewer than :data:`MIN_CLUSTERS` speeds."""
    speeds = np.array([s.spindle_speed for s in samples], dtype=float)
    if not np.all(np.isfinite(speeds)) or np.unique(np.round(speeds, 6)).size < MIN_CLUSTERS:
        return None
    _, key = np.unique(np.round(speeds, 6), return_inverse=True)
    return np.array([key[i] for i, s in enumerate(samples) for q in range(3) if np.isfinite(s.force[q])])


def cluster_covariance(J: np.ndarray, r: np.ndarray, clusters: np.ndarray) -> tuple[np.ndarray, int]:
    """Cluster-robust (sandwich) covariance of least-squares parameters and its degrees of freedom.

    Parameters
    ----------
    J : ndarray, shape (n, p)
        Weighted design (Jacobian) of the residuals.
    r : ndarray, shape (n,)
        Weighted residuals.
    clusters : ndarray of int, shape (n,)
        Cluster of each row.

    Returns
    -------
    ndarray, shape (p, p)
        (J'J)^-1 [sum_g J_g' r_g r_g' J_g] (J'J)^-1 G / (G - 1).
    int
        G - 1, the degrees of freedom of its Student-t intervals.

    Notes
    -----
    The cutting law's coefficients vary with cutting speed (and a mean force deviates from the
    linear law alike at one speed), so the residuals of cuts at one speed are correlated and the
    i.i.d. covariance understates the uncertainty. The sandwich with cuts clustered by spindle
    speed (Liang & Zeger 1986; Cameron & Miller 2015, small-sample factor G/(G-1), t with G-1
    degrees of freedom) holds whatever the correlation within a speed.
    """
    bread = np.linalg.pinv(J.T @ J)
    groups = np.unique(clusters)
    meat = np.zeros((J.shape[1], J.shape[1]))
    for g in groups:
        u = J[clusters == g].T @ r[clusters == g]
        meat += np.outer(u, u)
    G = groups.size
    return bread @ meat @ bread * G / max(G - 1, 1), max(G - 1, 1)


def with_law_error(values: np.ndarray, half: np.ndarray) -> np.ndarray:
    """95 % half-widths ``half`` of coefficients ``values`` widened by :data:`LAW_RELATIVE_ERROR`
    (in quadrature)."""
    return np.sqrt(half**2 + (stats.norm.ppf(0.975) * LAW_RELATIVE_ERROR * np.abs(values)) ** 2)


def _check(samples: list[MeanForceSample], edges: bool = True) -> np.ndarray:
    if len(samples) < 2:
        raise InvalidInputError("cuts", f"{len(samples)} stable cuts with forces", "at least 2")
    feeds = {round(s.feed_per_tooth, 12) for s in samples}
    if edges and len(feeds) < 2:
        raise InvalidInputError(
            "cuts.feed_per_tooth_mm", f"one feed ({next(iter(feeds)) * 1e3:g} mm)",
            "stable cuts at two or more feeds (cutting and edge forces separate only over the feed)",
        )
    has = np.array([np.any([np.isfinite(s.force[q]) for s in samples]) for q in range(3)])
    if not (has[0] or has[1]):
        raise InvalidInputError("signals", "no Fx_N or Fy_N", "mean Fx and/or Fy of the cuts")
    plane = bool(has[0] or has[1])
    return np.array([plane, plane, has[2]] + ([plane, plane, has[2]] if edges else [False] * 3))


def _solve(X: np.ndarray, y: np.ndarray, ident: np.ndarray, cuts: int) -> CuttingCoefficients:
    cols = np.flatnonzero(ident)
    A = X[:, cols]
    # columns differ by orders of magnitude (N/m² vs N/m); scale for a well-conditioned solve
    sc = np.linalg.norm(A, axis=0)
    sc[sc == 0] = 1.0
    As = A / sc
    theta_s, *_ = np.linalg.lstsq(As, y, rcond=None)
    theta = theta_s / sc
    r = y - A @ theta
    dof = max(y.size - cols.size, 0)
    values = np.full(6, np.nan)
    values[cols] = theta
    intervals = np.full((6, 2), np.nan)
    if dof > 0:
        s2 = float(r @ r) / dof
        cov = np.linalg.pinv(As.T @ As) * s2 / np.outer(sc, sc)
        half = stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(cov), 0.0))
        intervals[cols, 0] = theta - half
        intervals[cols, 1] = theta + half
    return CuttingCoefficients(
        values=values, intervals=intervals, identified=ident.copy(),
        residual_rms=float(np.sqrt(np.mean(r**2))) if r.size else 0.0, cuts=cuts, dof=dof,
    )


def fit_cutting_coefficients(samples: list[MeanForceSample]) -> CuttingCoefficients:
    """Six coefficients of the linear law by least squares on the mean forces of stable cuts.

    Parameters
    ----------
    samples : list of MeanForceSample
        Stable cuts at two or more feeds (all at one temperature, or use
        :func:`fit_temperature_law`).

    Returns
    -------
    CuttingCoefficients

    Raises
    ------
    InvalidInputError
        Fewer than two cuts or a single feed.
    """
    ident = _check(samples)
    X, y = _assemble(samples)
    return _solve(X, y, ident, len(samples))


def _channels(samples: list[MeanForceSample]) -> np.ndarray:
    """The scale group of each row: its channel (0-2), plus 3 for a recording that keeps its
    amplifier's offset where the cuts hold :data:`MIN_KIND_CUTS` or more of each kind."""
    kinds = sum(s.zeroed is True for s in samples) >= MIN_KIND_CUTS and \
        sum(s.zeroed is False for s in samples) >= MIN_KIND_CUTS
    return np.array([q + (3 if kinds and s.zeroed is False else 0)
                     for s in samples for q in range(3) if np.isfinite(s.force[q])], dtype=int)


#: cuts of each kind of recording (zeroed, offset kept) for each to have its own scale [-]
MIN_KIND_CUTS = 3


def _robust_wls(X: np.ndarray, y: np.ndarray, chan: np.ndarray, cols: np.ndarray, floor: np.ndarray,
                iterations: int = 8):
    """Huber-weighted least squares with a robust scale per group of rows ``chan`` (Huber's
    proposal 2): the channel, and the kind of recording (:func:`_channels`).

    Returns the coefficients on ``cols``, the per-row weights (1 / variance, Huber-downweighted)
    and the per-channel scale [N] (of the zeroed recordings where the kinds have their own).
    """
    A = X[:, cols]
    sc = np.linalg.norm(A, axis=0)
    sc[sc == 0] = 1.0
    As = A / sc
    w = np.ones(y.size)
    scale = np.full(6, np.nan)
    theta = np.zeros(cols.size)
    c = HUBER_C
    # E[min(Z^2, c^2)] for a standard normal Z: makes Huber's proposal-2 scale consistent
    beta = 2 * stats.norm.cdf(c) - 1 - 2 * c * stats.norm.pdf(c) + 2 * c**2 * stats.norm.sf(c)
    tiny = 1e-9 * max(float(np.max(np.abs(y))), 1.0)  # exact data: keep the weights finite
    for it in range(iterations):
        sw = np.sqrt(w)
        ts, *_ = np.linalg.lstsq(As * sw[:, None], y * sw, rcond=None)
        theta = ts / sc
        r = y - A @ theta
        for q in range(6):
            rq = r[chan == q]
            if not rq.size:
                continue
            if it == 0 or not np.isfinite(scale[q]):
                s_q = 1.4826 * float(np.median(np.abs(rq - np.median(rq))))
            else:
                s_q = scale[q]
            s_q = max(s_q, tiny)
            for _ in range(20):  # Huber's proposal 2, started from the MAD
                s_q = max(float(np.sqrt(np.mean(np.minimum(rq**2, (c * s_q) ** 2)) / beta)), tiny)
            scale[q] = max(s_q, floor[q])
        s_row = scale[chan]
        u = np.abs(r) / (c * s_row)
        w = np.where(u <= 1, 1.0, 1.0 / np.maximum(u, 1e-300)) / s_row**2
    return theta, w, np.where(np.isfinite(scale[:3]), scale[:3], scale[3:])


def _pure_error(samples: list[MeanForceSample]) -> np.ndarray:
    """Pooled scatter of the mean forces of repeated cuts (same geometry) per channel [N]."""
    groups: dict[tuple, list[np.ndarray]] = {}
    for s in samples:
        key = (s.flutes, round(s.axial_depth, 9), round(s.feed_per_tooth, 12), round(s.entry, 9),
               round(s.exit, 9), round(s.temperature, 6))
        groups.setdefault(key, []).append(s.force)
    out = np.full(3, np.nan)
    for q in range(3):
        ss, dof = 0.0, 0
        for forces in groups.values():
            v = np.array([f[q] for f in forces if np.isfinite(f[q])])
            if v.size >= 2:
                ss += float(np.sum((v - v.mean()) ** 2))
                dof += v.size - 1
        if dof >= 3:
            out[q] = np.sqrt(ss / dof)
    return out


def _pure_errors(samples: list[MeanForceSample], groups: np.ndarray) -> np.ndarray:
    """:func:`_pure_error` of each scale group of :func:`_channels` (6: the channels of the zeroed
    recordings, then of those that keep their offset; the same where the kinds share one)."""
    if not np.any(groups >= 3):
        return np.tile(_pure_error(samples), 2)
    return np.concatenate([_pure_error([s for s in samples if s.zeroed is not False]),
                           _pure_error([s for s in samples if s.zeroed is False])])


def fit_cutting_coefficients_tested(
    samples: list[MeanForceSample], alpha: float = EDGE_TEST_ALPHA, edges: bool | None = None
) -> CuttingCoefficients:
    """Cutting coefficients with edge terms only where the cuts identify them.

    Parameters
    ----------
    samples : list of MeanForceSample
        Stable cuts (at one temperature).
    alpha : float
        Level of the nested-model test (:data:`EDGE_TEST_ALPHA`).
    edges : bool, optional
        Force the decision (True: fit edge terms, False: hold them at zero); None: the test decides.

    Returns
    -------
    CuttingCoefficients
        With ``covariance``, ``edge_test`` and ``noise``.

    Raises
    ------
    InvalidInputError
        Fewer than two cuts, or no Fx/Fy; edge terms forced on with a single feed.

    Notes
    -----
    The mean force of a stable cut is linear in the coefficients (:func:`mean_force_design`).
    Cutting and edge terms separate only through the feed: with the feed varied on a few cuts,
    edge terms fitted regardless take up noise and pull K_t, K_r with them. So both models are
    fitted, cutting terms alone (p_0 columns) and with edge terms (p_1), by iteratively
    reweighted least squares with Huber weights and a robust scale (MAD of the residuals) per
    force channel — an amplifier offset that differs from cut to cut and an odd outlier enter as
    noise, not as a coefficient — and the F-test on the weighted residual sums decides. Where the
    cuts repeat a geometry, the scatter of the repeats (pure error) sets a lower bound on each
    channel's noise. The 95 % intervals are Student-t intervals from the weighted normal
    equations with that noise.
    """
    if len(samples) < 2:
        raise InvalidInputError("cuts", f"{len(samples)} stable cuts with forces", "at least 2")
    has = np.array([np.any([np.isfinite(s.force[q]) for s in samples]) for q in range(3)])
    if not (has[0] or has[1]):
        raise InvalidInputError("signals", "no Fx_N or Fy_N", "mean Fx and/or Fy of the cuts")
    if not 0 < alpha < 1:
        raise InvalidInputError("alpha", alpha, "a level in (0, 1)")
    plane = has[0] or has[1]
    ident_cut = np.array([plane, plane, has[2], False, False, False])
    ident_full = np.array([plane, plane, has[2], plane, plane, has[2]])
    feeds = {round(s.feed_per_tooth, 12) for s in samples}
    X, y = _assemble(samples)
    chan = _channels(samples)
    floor = np.nan_to_num(_pure_errors(samples, chan), nan=0.0)
    c0, c1 = np.flatnonzero(ident_cut), np.flatnonzero(ident_full)
    q = c1.size - c0.size
    n = y.size
    if edges is True and len(feeds) < 2:
        raise InvalidInputError("cuts.feed_per_tooth_mm", "one feed", "stable cuts at two or more feeds to fit edge terms")
    if len(feeds) < 2 or n - c1.size < 1:
        test = EdgeTest(False, float("nan"), float("nan"), (q, max(n - c1.size, 0)), alpha,
                        "edge terms held at zero: the stable cuts hold a single feed (or too few cuts), "
                        "which cannot separate edge from cutting forces")
    else:
        th1, w, scale = _robust_wls(X, y, chan, c1, floor)
        r1 = y - X[:, c1] @ th1
        sw = np.sqrt(w)
        A0 = X[:, c0]
        sc0 = np.linalg.norm(A0, axis=0)
        sc0[sc0 == 0] = 1.0
        t0, *_ = np.linalg.lstsq(A0 / sc0 * sw[:, None], y * sw, rcond=None)
        r0 = y - A0 @ (t0 / sc0)
        rss1, rss0 = float(w @ r1**2), float(w @ r0**2)
        d2 = n - c1.size
        f = max((rss0 - rss1) / q, 0.0) / (rss1 / d2) if rss1 > 0 else np.inf
        p = float(stats.f.sf(f, q, d2)) if np.isfinite(f) else 0.0
        ok = p < alpha
        test = EdgeTest(bool(ok), float(f), p, (q, d2), alpha,
                        (f"edge terms fitted: the cuts identify them (F = {f:.3g}, p = {p:.2g} < {alpha:g})" if ok else
                         f"edge terms held at zero: the cuts do not identify them (F = {f:.3g}, p = {p:.2g} >= {alpha:g})"))
    use_edges = test.identified if edges is None else bool(edges)
    if edges is not None and edges != test.identified:
        test = EdgeTest(use_edges, test.f_statistic, test.p_value, test.dof, alpha,
                        f"edge terms {'fitted' if use_edges else 'held at zero'} on request ({test.note})")
    ident = ident_full if use_edges else ident_cut
    cols = np.flatnonzero(ident)
    theta, w, scale = _robust_wls(X, y, chan, cols, floor)
    r = y - X[:, cols] @ theta
    dof = max(n - cols.size, 0)
    values = np.zeros(6)
    values[~ident_full] = np.nan
    values[cols] = theta
    cov = np.zeros((6, 6))
    cov[~ident_full, :] = np.nan
    cov[:, ~ident_full] = np.nan
    intervals = np.full((6, 2), np.nan)
    for k in np.flatnonzero(ident_full & ~ident):
        intervals[k] = 0.0
    if dof > 0:
        A = X[:, cols] * np.sqrt(w)[:, None]
        sc = np.linalg.norm(A, axis=0)
        sc[sc == 0] = 1.0
        # the weights carry the per-channel variance; the factor corrects for its estimate
        phi = max(float(w @ r**2) / dof, 1.0)
        c = np.linalg.pinv((A / sc).T @ (A / sc)) / np.outer(sc, sc) * phi
        half = stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(c), 0.0))
        groups = _row_clusters(samples)
        if groups is not None:
            cc, g_dof = cluster_covariance(A / sc, r * np.sqrt(w), groups)
            half_c = stats.t.ppf(0.975, g_dof) * np.sqrt(np.maximum(np.diag(cc / np.outer(sc, sc)), 0.0))
            # the wider of the two (the sandwich of a few clusters can come out narrow by chance);
            # the covariance keeps its correlations, its variances widened alike
            grow = np.divide(np.maximum(half_c, half), half, out=np.ones_like(half), where=half > 0)
            c = c * np.outer(grow, grow)
            half = half * grow
        half = with_law_error(theta, half)
        cov[np.ix_(cols, cols)] = c
        intervals[cols, 0] = theta - half
        intervals[cols, 1] = theta + half
    noise = np.where(has, scale, np.nan)
    return CuttingCoefficients(
        values=values, intervals=intervals, identified=ident.copy(),
        residual_rms=float(np.sqrt(np.mean(r**2))) if r.size else 0.0, cuts=len(samples), dof=dof,
        covariance=cov, edge_test=test, noise=noise, cut_ids=tuple(s.cut_id for s in samples),
    )


#: refits of the temperature law with the kinds of recording weighed by their scales
LAW_REWEIGHTS = 3


def fit_temperature_law(samples: list[MeanForceSample], reference_temperature: float | None = None,
                        edges: bool = True) -> TemperatureLawFit:
    """Coefficients and the exponent b of K(T) = K_std (T / T_ref)^(-b) (seed paper eq. 9, c = 1/T_ref).

    Parameters
    ----------
    samples : list of MeanForceSample
        Stable cuts at two or more temperatures (> 0 degC), at two or more feeds when ``edges``.
    reference_temperature : float, optional
        T_ref [degC]; default the lowest temperature of the cuts.
    edges : bool
        Fit edge terms (else they are held at zero, e.g. where
        :func:`fit_cutting_coefficients_tested` finds that the cuts do not identify them).

    Returns
    -------
    TemperatureLawFit
    """
    ident = _check(samples, edges)
    temps = np.array([s.temperature for s in samples])
    if np.unique(np.round(temps, 9)).size < 2:
        raise InvalidInputError("cuts.workpiece_temperature_degc", "one temperature", "cuts at two or more temperatures")
    if np.any(temps <= 0):
        raise InvalidInputError("cuts.workpiece_temperature_degc", float(temps.min()), "> 0 degC (the law needs c T > 0)")
    t_ref = float(temps.min()) if reference_temperature is None else float(reference_temperature)
    if not t_ref > 0:
        raise InvalidInputError("reference_temperature", t_ref, "> 0 degC")
    lr = np.log(temps / t_ref)

    def profile(b):
        X, y = _assemble(samples, np.exp(-b * lr))
        return _solve(X, y, ident, len(samples)), X, y

    # the residual is linear in K and smooth in b: scan b, then polish (b, K) together
    grid = np.linspace(-1.0, 3.0, 81)
    rss = [profile(b)[0].residual_rms for b in grid]
    b0 = float(grid[int(np.argmin(rss))])
    cols = np.flatnonzero(ident)
    k0 = profile(b0)[0].values[cols]
    sc = np.maximum(np.abs(k0), 1e-12)

    def resid(p):
        b, k = p[0], p[1:] * sc
        X, y = _assemble(samples, np.exp(-b * lr))
        return (X[:, cols] @ k - y) * weight

    # recordings that keep their amplifier's offset among zeroed ones: each kind and channel
    # weighed by the robust scale of its residuals, refitted until the scales settle
    chan = _channels(samples)  # one per row of _assemble
    weight = np.ones(chan.size)
    sol = least_squares(resid, np.concatenate([[b0], k0 / sc]), method="lm")
    for _ in range(LAW_REWEIGHTS if np.any(chan >= 3) else 0):
        r = sol.fun / weight
        scale = np.array([1.4826 * float(np.median(np.abs(r[chan == g]))) if np.any(chan == g) else 1.0
                          for g in range(6)])
        weight = 1.0 / np.maximum(scale, 1e-9 * max(float(np.max(np.abs(r))), 1.0))[chan]
        sol = least_squares(resid, sol.x, method="lm")
    b = float(sol.x[0])
    coef, _, _ = profile(b)
    if np.any(chan >= 3):  # the weighted fit's own coefficients, not those of the plain one at its b
        values = coef.values.copy()
        values[cols] = sol.x[1:] * sc
        coef = CuttingCoefficients(values, coef.intervals, coef.identified, coef.residual_rms, coef.cuts, coef.dof)
    J = sol.jac
    dof = max(J.shape[0] - J.shape[1], 1)
    s2 = float(sol.fun @ sol.fun) / dof
    cov = np.linalg.pinv(J.T @ J) * s2
    half = stats.t.ppf(0.975, dof) * np.sqrt(np.maximum(np.diag(cov), 0.0))
    groups = _row_clusters(samples)
    if groups is not None:
        cc, g_dof = cluster_covariance(J, sol.fun, groups)
        half = np.maximum(half, stats.t.ppf(0.975, g_dof) * np.sqrt(np.maximum(np.diag(cc), 0.0)))
    half_b = float(half[0])
    # the intervals of K_std from the joint fit (they include the uncertainty of b)
    half_k = with_law_error(coef.values[cols], half[1:] * sc)
    intervals = np.full((6, 2), np.nan)
    intervals[cols, 0] = coef.values[cols] - half_k
    intervals[cols, 1] = coef.values[cols] + half_k
    coef = CuttingCoefficients(coef.values, intervals, coef.identified, coef.residual_rms, coef.cuts, dof)
    return TemperatureLawFit(
        exponent_b=b, scale_c=1.0 / t_ref, reference_temperature=t_ref,
        b_interval=(b - half_b, b + half_b), coefficients=coef, temperatures=np.unique(temps),
    )
