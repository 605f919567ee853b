"""Modal fit of measured tool-point receptances (xx, yy and cross terms) with automatic model order.

Three steps, as in experimental modal analysis practice but without a GUI:

1. Poles by the least-squares complex-frequency-domain estimator (LSCF, Guillaume et al. 2003) for
   a range of polynomial orders, all FRFs of a direction group sharing one common denominator.
2. A stabilisation diagram read automatically: a pole is stable when a pole of the next lower order
   lies within 1 % in frequency and 10 % in damping; stable poles are clustered over the orders and
   a cluster that persists over enough orders is a physical mode.
3. Modal constants by least squares at fixed poles (LSFD) with lower and upper residual terms, then
   a joint nonlinear refinement of all poles and mode vectors (``scipy.optimize.least_squares``).

The fitted model has exactly the system-spec form (``system.md``): each mode contributes
d dᵀ / (k (1 − (w/wn)² + 2iζ w/wn)) with real mode vector v = d/√k (proportional damping).
Directions joined by a measured cross term are fitted together and may give oblique modes; a
direction measured only by its driving point gives modes along that axis.

References
----------
P. Guillaume, P. Verboven, S. Vanlanduit, H. Van der Auweraer, B. Peeters, "A poly-reference
implementation of the least-squares complex frequency-domain estimator", IMAC XXI, 2003.
D. J. Ewins, *Modal Testing: Theory, Practice and Application*, 2nd ed., 2000 (residual terms,
ch. 4.3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.optimize import least_squares

from ..errors import InvalidInputError
from ..model import Frf, ModalSet

_AXES = "xyz"


@dataclass(frozen=True)
class StabilisationDiagram:
    """Poles found at each model order.

    Parameters
    ----------
    group : str
        Directions fitted together (``"x"``, ``"xy"``).
    order : ndarray of int
        Polynomial order of each pole.
    freq : ndarray
        Natural frequency of each pole [Hz].
    zeta : ndarray
        Damping ratio of each pole [-].
    stable : ndarray of bool
        Whether the pole is stable in frequency and damping with respect to the next lower order.
    selected_freq : ndarray
        Frequencies of the poles selected as modes [Hz].
    """

    group: str
    order: np.ndarray
    freq: np.ndarray
    zeta: np.ndarray
    stable: np.ndarray
    selected_freq: np.ndarray


@dataclass(frozen=True)
class ModalFit:
    """A modal model fitted to measured receptances.

    Parameters
    ----------
    modes : ModalSet
        The modes in SI (system-spec form).
    mode_error : ndarray
        Fit error of each mode: relative RMS residual of all its group's FRFs in its half-power
        band widened to ±3 ζ fn [-].
    overall_error : float
        Relative RMS residual over every measured FRF and frequency [-].
    frfs : tuple of Frf
        The measured FRFs the fit used.
    fitted : tuple of ndarray
        Fitted receptance at the frequencies of each measured FRF [m/N] (modes plus residuals).
    modal_only : tuple of ndarray
        Receptance of the modes alone at the same frequencies [m/N].
    diagrams : tuple of StabilisationDiagram
        One per direction group.
    """

    modes: ModalSet
    mode_error: np.ndarray
    overall_error: float
    frfs: tuple[Frf, ...]
    fitted: tuple[np.ndarray, ...]
    modal_only: tuple[np.ndarray, ...]
    diagrams: tuple[StabilisationDiagram, ...]


# ------------------------------------------------------------------------------------ LSCF
def lscf_poles(
    freqs: Sequence[np.ndarray], frfs: Sequence[np.ndarray], order: int, f_max: float
) -> np.ndarray:
    """Continuous-time poles of the common-denominator LSCF estimate of one polynomial order.

    Parameters
    ----------
    freqs : list of ndarray
        Frequencies of each FRF [Hz].
    frfs : list of ndarray of complex
        The FRFs (any consistent unit; each is scaled to unit RMS internally).
    order : int
        Denominator polynomial order (number of poles, conjugates included).
    f_max : float
        Upper end of the band [Hz]; sampling period Ts = 1 / (2 f_max).

    Returns
    -------
    ndarray of complex
        Poles s = -ζ wn + i wd with positive imaginary part and negative real part [rad/s].

    Notes
    -----
    Guillaume et al. (2003), eqs. (4)-(11): with z = exp(i w Ts), H ≈ N_o(z)/A(z), real
    coefficients; β_o is eliminated from the normal equations (reduced matrix M = Σ T − Sᵀ R⁻¹ S)
    and α is found with its highest coefficient fixed to 1.
    """
    ts = 1.0 / (2.0 * f_max)
    p = order
    M = np.zeros((p + 1, p + 1))
    for f, h in zip(freqs, frfs):
        h = h / np.sqrt(np.mean(np.abs(h) ** 2))
        z = np.exp(1j * 2 * np.pi * f * ts)
        X = z[:, None] ** np.arange(p + 1)[None, :]
        Y = -h[:, None] * X
        R = (X.conj().T @ X).real
        S = (X.conj().T @ Y).real
        T = (Y.conj().T @ Y).real
        M += T - S.T @ np.linalg.solve(R, S)
    try:
        a = np.linalg.solve(M[:p, :p], -M[:p, p])
    except np.linalg.LinAlgError:
        a = np.linalg.lstsq(M[:p, :p], -M[:p, p], rcond=None)[0]
    alpha = np.concatenate([a, [1.0]])
    zr = np.roots(alpha[::-1])
    zr = zr[np.abs(zr) > 0]
    s = np.log(zr) / ts
    keep = (s.imag > 0) & (s.real < 0)
    return s[keep]


def _pole_fz(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    wn = np.abs(s)
    return wn / (2 * np.pi), -s.real / wn


def stabilisation(
    freqs, frfs, f_band: tuple[float, float], max_order: int, group: str,
    f_tol: float = 0.01, zeta_tol: float = 0.10, min_fraction: float = 0.3,
) -> tuple[StabilisationDiagram, np.ndarray, np.ndarray, np.ndarray]:
    """Run LSCF over orders 2..max_order and select the persistent poles.

    Returns
    -------
    diagram : StabilisationDiagram
    freq, zeta : ndarray
        Selected poles [Hz], [-], sorted by frequency.
    persistence : ndarray
        Number of orders in which each selected pole was stable.
    """
    f_lo, f_hi = f_band
    orders = list(range(2, max_order + 1, 2))
    rows = []
    prev = None
    for p in orders:
        fn, zt = _pole_fz(lscf_poles(freqs, frfs, p, f_hi))
        inside = (fn > f_lo) & (fn < f_hi) & (zt < 0.5)
        fn, zt = fn[inside], zt[inside]
        stable = np.zeros(fn.size, dtype=bool)
        if prev is not None and prev[0].size:
            for i in range(fn.size):
                df = np.abs(prev[0] - fn[i]) / fn[i]
                j = int(np.argmin(df))
                stable[i] = df[j] < f_tol and abs(prev[1][j] - zt[i]) < zeta_tol * zt[i]
        rows += [(p, a, b, c) for a, b, c in zip(fn, zt, stable)]
        prev = (fn, zt)
    arr = np.array([(r[0], r[1], r[2], r[3]) for r in rows], dtype=float).reshape(-1, 4)
    order_a, f_a, z_a, st_a = arr[:, 0].astype(int), arr[:, 1], arr[:, 2], arr[:, 3].astype(bool)
    # cluster the stable poles by frequency: a physical mode reappears order after order
    idx = np.argsort(f_a[st_a])
    fs, zs, os_ = f_a[st_a][idx], z_a[st_a][idx], order_a[st_a][idx]
    clusters: list[list[int]] = []
    for i in range(fs.size):
        if clusters and (fs[i] - fs[clusters[-1][0]]) / fs[i] < f_tol:
            clusters[-1].append(i)
        else:
            clusters.append([i])
    need = max(3, int(np.ceil(min_fraction * len(orders))))
    sel_f, sel_z, pers = [], [], []
    for c in clusters:
        n_orders = len(set(os_[c]))
        if n_orders >= need:
            # the highest orders estimate best once the mode is captured; take the median of the
            # upper half to be robust to the first, still biased, appearances
            cc = sorted(c, key=lambda i: os_[i])[len(c) // 2:]
            sel_f.append(float(np.median(fs[cc])))
            sel_z.append(float(np.median(zs[cc])))
            pers.append(n_orders)
    diagram = StabilisationDiagram(
        group=group, order=order_a, freq=f_a, zeta=z_a, stable=st_a, selected_freq=np.array(sel_f)
    )
    return diagram, np.array(sel_f), np.array(sel_z), np.array(pers, dtype=int)


# ------------------------------------------------------------------------------------ model
def _basis(f: np.ndarray, fn: np.ndarray, zeta: np.ndarray) -> np.ndarray:
    """1 / (1 - r² + 2iζr) for every frequency and mode, shape (nf, nm)."""
    r = f[:, None] / fn[None, :]
    return 1.0 / (1.0 - r**2 + 2j * zeta[None, :] * r)


def _residual_basis(f: np.ndarray, f_lo: float, f_hi: float) -> np.ndarray:
    """Lower residual (mass-like, ∝ -1/w², scaled at f_lo) and upper residual (constant)."""
    f = np.maximum(f, 1e-9 * max(f_hi, 1.0))
    return np.column_stack([-(f_lo / f) ** 2, np.ones_like(f)]).astype(complex)


def fit_modes(
    frfs: Sequence[Frf],
    n_modes: int | None = None,
    freq_range: tuple[float, float] | None = None,
    max_order: int = 40,
    min_contribution: float = 0.03,
) -> ModalFit:
    """Fit modes to measured tool-point receptances.

    Parameters
    ----------
    frfs : sequence of Frf
        Measured receptances [m/N]; ``excitation``/``response`` in ``"x"``, ``"y"``, ``"z"``. A
        pair and its reciprocal (xy and yx) may both be given.
    n_modes : int, optional
        Number of modes per direction group; default: chosen automatically from the
        stabilisation diagram.
    freq_range : (float, float), optional
        Band fitted [Hz]; default the measured band (0 Hz excluded).
    max_order : int
        Highest LSCF polynomial order of the stabilisation diagram (even, >= 4).
    min_contribution : float
        A mode whose peak contribution is below this fraction of its group's largest FRF
        amplitude is dropped in automatic selection (noise poles) [-].

    Returns
    -------
    ModalFit

    Raises
    ------
    InvalidInputError
        Unusable input (no FRF, non-finite values, too few lines, no mode found).
    """
    if not frfs:
        raise InvalidInputError("frfs", "[]", "at least one measured FRF")
    if max_order < 4 or max_order % 2:
        raise InvalidInputError("max_order", max_order, "an even integer >= 4")
    if n_modes is not None and not 1 <= n_modes <= 50:
        raise InvalidInputError("n_modes", n_modes, "an integer in [1, 50] or null (automatic)")
    data = []
    for i, m in enumerate(frfs):
        f = np.ascontiguousarray(m.freq, dtype=float)
        h = np.ascontiguousarray(m.receptance, dtype=complex)
        if m.excitation not in _AXES or m.response not in _AXES:
            raise InvalidInputError(f"frfs[{i}].excitation", (m.excitation, m.response), '"x", "y" or "z"')
        if f.shape != h.shape or f.ndim != 1:
            raise InvalidInputError(f"frfs[{i}]", f"shapes {f.shape} and {h.shape}", "equal 1-D shapes")
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(h))):
            raise InvalidInputError(f"frfs[{i}]", "non-finite values", "finite numbers")
        lo, hi = (f[f > 0].min() if np.any(f > 0) else 0.0, f.max()) if freq_range is None else freq_range
        keep = (f >= lo) & (f <= hi) & (f > 0)
        if keep.sum() < 8:
            raise InvalidInputError(f"frfs[{i}].freq", f"{int(keep.sum())} lines in the band", "at least 8")
        data.append((m, f[keep], h[keep], _AXES.index(m.response), _AXES.index(m.excitation)))

    # directions joined by a measured cross term are fitted together
    parent = list(range(3))

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a

    for _, _, _, r, e in data:
        parent[find(r)] = find(e)
    groups: dict[int, list[int]] = {}
    for k, (_, _, _, r, e) in enumerate(data):
        groups.setdefault(find(r), []).append(k)

    omega, zeta, stiff, dirs, errs, diagrams = [], [], [], [], [], []
    fitted: list[np.ndarray | None] = [None] * len(data)
    modal: list[np.ndarray | None] = [None] * len(data)
    for members in groups.values():
        axes = sorted({data[k][3] for k in members} | {data[k][4] for k in members})
        gname = "".join(_AXES[a] for a in axes)
        res = _fit_group([data[k] for k in members], axes, gname, n_modes, max_order, min_contribution)
        fn, zt, V, resid, diag = res
        diagrams.append(diag)
        for j in range(fn.size):
            v = np.zeros(3)
            v[axes] = V[j]
            nv = np.linalg.norm(v)
            omega.append(2 * np.pi * fn[j])
            zeta.append(zt[j])
            stiff.append(1.0 / nv**2)
            d = v / nv
            # sign convention: largest component positive (d and -d give the same receptance)
            dirs.append(d if d[np.argmax(np.abs(d))] > 0 else -d)
        for k, full, only in zip(members, resid["fitted"], resid["modal"]):
            fitted[k] = full
            modal[k] = only
        errs += list(resid["mode_error"])
    modes = ModalSet(
        omega_n=np.array(omega), zeta=np.array(zeta), stiffness=np.array(stiff),
        direction=np.array(dirs).reshape(-1, 3),
    )
    order = np.argsort(modes.omega_n)
    modes = ModalSet(modes.omega_n[order], modes.zeta[order], modes.stiffness[order], modes.direction[order])
    num = sum(float(np.sum(np.abs(fitted[k] - d[2]) ** 2)) for k, d in enumerate(data))
    den = sum(float(np.sum(np.abs(d[2]) ** 2)) for d in data)
    used = tuple(Frf(d[0].excitation, d[0].response, d[1], d[2]) for d in data)
    return ModalFit(
        modes=modes,
        mode_error=np.array(errs)[order],
        overall_error=float(np.sqrt(num / den)),
        frfs=used,
        fitted=tuple(fitted),
        modal_only=tuple(modal),
        diagrams=tuple(diagrams),
    )


def _fit_group(items, axes, gname, n_modes, max_order, min_contribution):
    na = len(axes)
    pos = {a: i for i, a in enumerate(axes)}
    freqs = [it[1] for it in items]
    hs = [it[2] for it in items]
    f_lo = min(f.min() for f in freqs)
    f_hi = max(f.max() for f in freqs)
    diag, fn, zt, pers = stabilisation(freqs, hs, (f_lo, f_hi), max_order, gname)
    if n_modes is not None and fn.size > n_modes:
        # the most persistent poles are the physical ones; among equals prefer the larger peak
        keep = np.argsort(-pers, kind="stable")[:n_modes]
        fn, zt = fn[np.sort(keep)], zt[np.sort(keep)]
    if fn.size == 0 or (n_modes is not None and fn.size < n_modes):
        # fall back to the highest order's poles, largest first (n_modes forced or nothing stable)
        want = n_modes or 1
        s = lscf_poles(freqs, hs, max_order, f_hi)
        f_all, z_all = _pole_fz(s)
        ok = (f_all > f_lo) & (f_all < f_hi) & (z_all < 0.5)
        f_all, z_all = f_all[ok], z_all[ok]
        have = list(zip(fn, zt))
        extra = [(a, b) for a, b in zip(f_all, z_all) if all(abs(a - c) / a > 0.01 for c, _ in have)]
        peak = [max(np.abs(_basis(f, np.array([a]), np.array([b]))).max() for f in freqs) for a, b in extra]
        for i in np.argsort(peak)[::-1][: max(0, want - len(have))]:
            have.append(extra[i])
        if not have:
            raise InvalidInputError(f"frfs ({gname})", "no pole found", "FRFs with at least one resonance in band")
        have.sort()
        fn = np.array([a for a, _ in have])
        zt = np.array([b for _, b in have])

    scale = [np.sqrt(np.mean(np.abs(h) ** 2)) for h in hs]

    def lsfd(fn, zt):
        """Real modal constants A_rs per mode for each FRF, residuals per FRF."""
        A = np.zeros((len(items), fn.size))
        Rres = np.zeros((len(items), 2))
        for k, (f, h) in enumerate(zip(freqs, hs)):
            B = np.hstack([_basis(f, fn, zt), _residual_basis(f, f_lo, f_hi)])
            # real unknowns: stack real and imaginary parts
            sol = np.linalg.lstsq(np.vstack([B.real, B.imag]), np.concatenate([h.real, h.imag]), rcond=None)[0]
            A[k], Rres[k] = sol[: fn.size], sol[fn.size:]
        return A, Rres

    A, Rres = lsfd(fn, zt)
    # mode vectors v (v_r v_s = A_rs) from driving points, signs and missing ones from cross terms
    V = np.zeros((fn.size, na))
    for j in range(fn.size):
        for k, it in enumerate(items):
            r, e = it[3], it[4]
            if r == e:
                V[j, pos[r]] = np.sqrt(max(A[k, j], 0.0))
        for k, it in enumerate(items):
            r, e = it[3], it[4]
            if r != e:
                a, b = pos[r], pos[e]
                if V[j, a] > 0 and V[j, b] > 0:
                    V[j, b] = np.copysign(V[j, b], A[k, j] * np.sign(V[j, a]))
                elif V[j, a] > 0:
                    V[j, b] = A[k, j] / V[j, a]
                elif V[j, b] > 0:
                    V[j, a] = A[k, j] / V[j, b]
    good = np.linalg.norm(V, axis=1) > 0
    fn, zt, V = fn[good], zt[good], V[good]
    if fn.size == 0:
        raise InvalidInputError(f"frfs ({gname})", "no mode with a positive driving-point constant",
                                "FRFs of a passive structure")

    def model(params, nm):
        lw = params[:nm]
        lz = params[nm: 2 * nm]
        Vv = params[2 * nm: 2 * nm + nm * na].reshape(nm, na)
        res = params[2 * nm + nm * na:].reshape(len(items), 2)
        out, only = [], []
        for k, (f, it) in enumerate(zip(freqs, items)):
            Am = Vv[:, pos[it[3]]] * Vv[:, pos[it[4]]]
            m = _basis(f, np.exp(lw), np.exp(lz)) @ Am
            only.append(m)
            out.append(m + _residual_basis(f, f_lo, f_hi) @ res[k])
        return out, only

    def residuals(params, nm):
        out, _ = model(params, nm)
        r = [(o - h) / s for o, h, s in zip(out, hs, scale)]
        r = np.concatenate(r)
        return np.concatenate([r.real, r.imag])

    def refine(fn, zt, V, Rres):
        nm = fn.size
        p0 = np.concatenate([np.log(fn), np.log(zt), V.ravel(), Rres.ravel()])
        sol = least_squares(residuals, p0, args=(nm,), method="lm", x_scale="jac", max_nfev=200 * p0.size)
        p = sol.x
        return np.exp(p[:nm]), np.exp(p[nm: 2 * nm]), p[2 * nm: 2 * nm + nm * na].reshape(nm, na), p[2 * nm + nm * na:].reshape(-1, 2)

    fn, zt, V, Rres = refine(fn, zt, V, Rres)
    if n_modes is None:
        # drop noise poles: a mode whose peak contribution is a small fraction of the response
        peak_h = max(np.abs(h).max() for h in hs)
        contrib = np.array([
            max(np.abs(_basis(f, fn[j:j + 1], zt[j:j + 1])[:, 0] * V[j, pos[it[3]]] * V[j, pos[it[4]]]).max()
                for f, it in zip(freqs, items))
            for j in range(fn.size)
        ])
        keep = (contrib >= min_contribution * peak_h) & (zt < 0.3)
        if 0 < keep.sum() < fn.size:
            fn, zt, V, Rres = refine(fn[keep], zt[keep], V[keep], Rres)
    params = np.concatenate([np.log(fn), np.log(zt), V.ravel(), Rres.ravel()])
    out, only = model(params, fn.size)
    mode_err = []
    for j in range(fn.size):
        num = den = 0.0
        for f, h, o in zip(freqs, hs, out):
            band = np.abs(f - fn[j]) <= max(3 * zt[j] * fn[j], 2 * np.median(np.diff(f)))
            num += float(np.sum(np.abs(o[band] - h[band]) ** 2))
            den += float(np.sum(np.abs(h[band]) ** 2))
        mode_err.append(np.sqrt(num / den) if den > 0 else np.nan)
    diag = StabilisationDiagram(diag.group, diag.order, diag.freq, diag.zeta, diag.stable, fn.copy())
    return fn, zt, V, {"fitted": out, "modal": only, "mode_error": mode_err}, diag


def synthesize_frf(modes: ModalSet, freq: np.ndarray, excitation: str, response: str) -> np.ndarray:
    """Receptance of ``modes`` between two directions at ``freq`` [Hz]; [m/N]."""
    g = modes.receptance(2 * np.pi * np.asarray(freq, dtype=float))
    return g[:, _AXES.index(response), _AXES.index(excitation)]
