"""Multi-frequency solution of milling stability (Merdol & Altintas 2004).

The directional matrix of the cut is periodic (period ``P``: the tooth period for uniform pitch,
the spindle period for variable pitch). With its Fourier coefficients ``C_d`` and a vibration
``x(t) = sum_k X_k exp(i (omega_c + k omega_P) t)`` the delay equation becomes, harmonic by
harmonic (Merdol & Altintas 2004),

    F_r = (a K_t / 2) sum_k sum_j C_{j, r-k} (1 - exp(-i (omega_c + k omega_P) tau_j)) G(omega_c + k omega_P) F_k

(``j`` runs over groups of flutes with delay ``tau_j``; one group of delay ``P`` for uniform
pitch). A real depth ``a = 2 / (K_t mu)`` exists where an eigenvalue ``mu`` of that harmonic
matrix is real and positive. Per spindle speed the candidate chatter frequencies ``omega_c`` are
swept over (0, omega_P / 2] (every harmonic and its mirror covers each frequency once), the roots
of ``Im mu`` are bracketed along continued eigenvalue branches and refined by regula falsi.

The harmonics ``k`` run over ``-K .. K-1`` so that the set of frequencies is mirror-symmetric at
``omega_c = omega_P / 2``: there the matrix is similar to a real one and its real eigenvalues are
the solutions with a real Floquet multiplier (for a variable-pitch cutter, also at
``omega_c = 0``, with harmonics ``-K .. K``). Such a solution is reported as ``"flip"`` when it
doubles the period of the cutter's symmetry (the tooth period for uniform pitch; for a pitch
pattern repeating s times per revolution, 1/s revolution); every other root is ``"hopf"``.
``K`` is chosen so the harmonics cover the receptance band. ``options.harmonics`` truncates the
Fourier series of the directional matrix at that order (``0``: only its average, which is the
zero-order solution of Altintas & Budak); ``None`` keeps every coupling between the harmonics.

References
----------
S. D. Merdol, Y. Altintas, "Multi frequency solution of chatter stability for low immersion
milling", J. Manuf. Sci. Eng. 126 (2004) 459-466.
E. Budak, Y. Altintas, "Analytical prediction of chatter stability in milling, Part I: general
formulation", J. Dyn. Syst. Meas. Control 120 (1998) 22-30.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from ..results import StabilityLobes
from .frf import Receptance, directional_fourier, folded_grid, receptance_of
from .problem import Progress, StabilityProblem
from .zoa import _finish, check_speeds

#: harmonics cover the receptance up to this multiple of the highest natural frequency (the
#: boundary of the benchmark converges as 1/WINDOW^2 or faster: -1.8 % at 2, -0.15 % at 4, < 0.01 % at 8)
WINDOW = 4.0
#: frequency steps per half-power bandwidth of the sharpest mode when bracketing roots
_STEPS_PER_BANDWIDTH = 10
#: most harmonics -K .. K-1 of the fundamental (the harmonic matrix is 4K x 4K)
K_MAX = 96
#: fewest candidate chatter frequencies per half fundamental: when a resonance is wider than the
#: fundamental, several harmonics share it and their eigenvalue branches pass close to each other;
#: coarser steps then lose track of a branch and miss its root (one-flute slotting at 2834 Hz,
#: zeta = 0.03, 15000 rpm: found with 64 points, missed with 32)
_MIN_POINTS = 64
#: regula-falsi refinements of each bracketed root
_REFINE = 4


@dataclass(frozen=True)
class HarmonicSystem:
    """The harmonic matrix of one spindle speed, as a function of the chatter frequency.

    Parameters
    ----------
    omega_p : float
        Fundamental frequency of the periodic system [rad/s].
    k : ndarray of int
        Harmonic indices, ``-K .. K-1``.
    coeff_cols : ndarray of complex, shape (groups, 2K, 4K, 2)
        Directional Fourier coefficients ``C_{j, r-k}[a, b]`` arranged as (j, k, (r, a), b) [-].
    delays : ndarray, shape (groups,)
        Delay of each group [s].
    receptance : Receptance
        The receptance.
    """

    omega_p: float
    k: np.ndarray
    coeff_cols: np.ndarray
    delays: np.ndarray
    receptance: Receptance

    def matrix(self, omega_c: np.ndarray) -> np.ndarray:
        """Harmonic matrices at chatter frequencies ``omega_c`` [rad/s]; shape (n, 4K, 4K)."""
        omega_c = np.atleast_1d(np.asarray(omega_c, dtype=float))
        freqs = omega_c[:, None] + self.k[None, :] * self.omega_p  # (n, 2K)
        g = self.receptance.at(freqs)  # (n, 2K, 2, 2)
        # delay factor per group and harmonic: (n, groups, 2K)
        e = 1.0 - np.exp(-1j * freqs[:, None, :] * self.delays[None, :, None])
        n, two_k = omega_c.size, self.k.size
        # M[(r, a), (k, c)] = sum_j sum_b C[j, r, k, a, b] e[j, k] G[k, b, c], as one batched matmul
        # per group: (k, (r a), b) @ (n, k, b, c) -> (n, k, (r a), c)
        out = np.zeros((n, two_k, 2 * two_k, 2), dtype=complex)
        for j in range(self.coeff_cols.shape[0]):
            cj = self.coeff_cols[j]
            out += np.matmul(cj[None], e[:, j, :, None, None] * g)
        return out.transpose(0, 2, 1, 3).reshape(n, 2 * two_k, 2 * two_k)

    def mirror(self) -> np.ndarray:
        """The permutation J (harmonic k to -k-1, same direction) as an index array."""
        two_k = self.k.size
        blocks = np.arange(two_k)[::-1]
        return (2 * blocks[:, None] + np.arange(2)[None, :]).ravel()


def harmonic_system(problem: StabilityProblem, receptance: Receptance, omega_spindle: float,
                    harmonics: int | None, centred: bool = False) -> HarmonicSystem:
    """Build the :class:`HarmonicSystem` of ``problem`` at one spindle speed [rad/s].

    ``centred`` takes the harmonics ``-K .. K`` (mirror-symmetric at ``omega_c = 0``) instead of
    ``-K .. K-1`` (mirror-symmetric at ``omega_c = omega_P / 2``).
    """
    N = problem.flutes
    kr = problem.K_r / problem.K_t
    uniform = problem.uniform_pitch
    omega_p = N * omega_spindle if uniform else omega_spindle
    top = WINDOW * float(np.max(receptance.omega_n)) if not receptance.measured else receptance.band
    K = min(K_MAX, max(1, int(np.ceil(top / omega_p))))
    k = np.arange(-K, K + 1) if centred else np.arange(-K, K)
    d = k[:, None] - k[None, :]  # r - k, in harmonics of omega_p
    if uniform:
        # all flutes in one group: only spindle harmonics that are multiples of N survive
        b = directional_fourier(problem.entry, problem.exit, kr, N * d.ravel()).reshape(d.shape + (2, 2))
        coeff = (N * b)[None]
        delays = np.array([2 * np.pi / omega_p])
    else:
        b = directional_fourier(problem.entry, problem.exit, kr, d.ravel()).reshape(d.shape + (2, 2))
        theta = problem.flute_angles
        phase = np.exp(-1j * d[None, :, :] * theta[:, None, None])
        coeff = phase[..., None, None] * b[None]
        # flute j removes the surface left by flute j-1, one pitch angle earlier
        delays = np.roll(problem.pitch, 1) / omega_spindle
    if harmonics is not None:
        coeff = np.where((np.abs(d) > harmonics)[None, :, :, None, None], 0.0, coeff)
    groups, two_k = coeff.shape[:2]
    cols = coeff.transpose(0, 2, 1, 3, 4).reshape(groups, two_k, 2 * two_k, 2)
    return HarmonicSystem(omega_p=float(omega_p), k=k, coeff_cols=np.ascontiguousarray(cols),
                          delays=np.ascontiguousarray(delays, dtype=float), receptance=receptance)


def _dominant_frequency(hs: HarmonicSystem, omega_c: float, mu: complex) -> float:
    """|omega_c + k omega_P| of the harmonic with the largest displacement in the eigenvector [Hz]."""
    m = hs.matrix(np.array([omega_c]))[0]
    w, v = np.linalg.eig(m)
    vec = v[:, int(np.argmin(np.abs(w - mu)))]
    freqs = omega_c + hs.k * hs.omega_p
    g = hs.receptance.at(freqs)
    x = np.einsum("kab,kb->ka", g, vec.reshape(-1, 2))
    return float(abs(freqs[int(np.argmax(np.linalg.norm(x, axis=1)))]) / (2 * np.pi))


def _nearest(values: np.ndarray, target: complex) -> complex:
    return complex(values[int(np.argmin(np.abs(values - target)))])


def _speed_roots(hs: HarmonicSystem, grid: np.ndarray, K_t: float, max_depth: float,
                 symmetry_omega: float, hs0: HarmonicSystem | None = None):
    """Smallest critical depth at one speed: (depth [m], chatter frequency [Hz], kind) or None."""
    q_min = 0.5 / max_depth  # q = K_t mu / 2 = 1 / a; smaller q cannot reach max_depth
    mats = hs.matrix(grid)
    mus = np.linalg.eigvals(mats)  # (n, m)
    q = 0.5 * K_t * mus
    best = (np.inf, np.nan, "", 0j)
    # continue each eigenvalue to the next frequency by nearest neighbour
    dist = np.abs(q[:-1, :, None] - q[1:, None, :])
    nxt = np.argmin(dist, axis=2)  # (n-1, m)
    q_next = np.take_along_axis(q[1:], nxt, axis=1)
    scale = np.maximum(np.abs(q[:-1]), np.abs(q_next))
    smooth = np.take_along_axis(dist, nxt[..., None], axis=2)[..., 0] < 0.5 * scale
    s0 = q[:-1].imag
    s1 = q_next.imag
    cand = smooth & ((s0 <= 0) != (s1 <= 0)) & (np.maximum(q[:-1].real, q_next.real) > q_min)
    # the last segment ends at the flip frequency, where a flip branch has Im q = 0 by symmetry:
    # those roots are taken exactly below, not bracketed here
    cand[-1, :] = False
    for i, b in zip(*np.nonzero(cand)):
        w0, w1 = grid[i], grid[i + 1]
        qa, qb = q[i, b], q_next[i, b]
        for _ in range(_REFINE):
            t = qa.imag / (qa.imag - qb.imag)
            wt = w0 + t * (w1 - w0)
            mus_t = np.linalg.eigvals(hs.matrix(np.array([wt]))[0])
            qt = 0.5 * K_t * _nearest(mus_t, (qa + t * (qb - qa)) / (0.5 * K_t))
            if (qt.imag <= 0) == (qa.imag <= 0):
                w0, qa = wt, qt
            else:
                w1, qb = wt, qt
        t = qa.imag / (qa.imag - qb.imag) if qa.imag != qb.imag else 0.5
        wt = w0 + t * (w1 - w0)
        qr = qa.real + t * (qb.real - qa.real)
        if qr > 0 and 1.0 / qr < best[0]:
            best = (1.0 / qr, wt, "hopf", (qa + t * (qb - qa)) / (0.5 * K_t))
    half = hs.omega_p / 2
    mu = _largest_real_eigenvalue(hs, mats[-1])
    if mu is not None and 2.0 / (K_t * mu) < best[0]:
        best = (2.0 / (K_t * mu), half, "real", complex(mu))
    if hs0 is not None:
        # variable pitch: the revolution map can also lose stability with a real multiplier +1
        # (chatter at spindle harmonics; for a near-uniform cutter, the tooth-period flip)
        mu0 = _largest_real_eigenvalue(hs0, hs0.matrix(np.array([0.0]))[0])
        if mu0 is not None and 2.0 / (K_t * mu0) < best[0]:
            best = (2.0 / (K_t * mu0), 0.0, "real", complex(mu0))
    if not np.isfinite(best[0]):
        return None
    a, wc, kind, mu = best
    system = hs0 if (hs0 is not None and wc == 0.0) else hs
    f = _dominant_frequency(system, wc, mu)
    if kind == "real":
        kind = _kind_of_real_multiplier(f, symmetry_omega)
    return a, f, kind


def _kind_of_real_multiplier(freq_hz: float, symmetry_omega: float) -> str:
    """"flip" if chatter at ``freq_hz`` doubles the period of the cutter's symmetry, else "hopf".

    With a real multiplier the chatter frequency is ``(n / 2) * symmetry_omega`` for an integer n;
    the multiplier of the map over one symmetry period is ``exp(i pi n)``: -1 (period doubling)
    for odd n. Even n (a multiplier +1, possible only with unequal delays) is not a flip.
    """
    ratio = 2 * freq_hz * 2 * np.pi / symmetry_omega
    n = round(ratio)
    return "flip" if n % 2 == 1 and abs(ratio - n) < 1e-6 * max(1.0, ratio) else "hopf"


def symmetry_frequency(problem: StabilityProblem, omega_spindle: float) -> float:
    """Fundamental frequency of the cutter's own period [rad/s]: ``s * Omega`` for a flute pattern
    that repeats s times per revolution (s = N for uniform pitch: the tooth-passing frequency)."""
    pitch = np.asarray(problem.pitch, dtype=float)
    n = pitch.size
    for p in range(1, n + 1):
        if n % p == 0 and np.allclose(np.roll(pitch, p), pitch, rtol=0, atol=1e-9):
            return (n // p) * omega_spindle
    return omega_spindle


def _largest_real_eigenvalue(hs: HarmonicSystem, m: np.ndarray) -> float | None:
    """Largest real positive eigenvalue of a mirror-symmetric harmonic matrix, or None.

    At ``omega_c = omega_P / 2`` (harmonics ``-K .. K-1``) and at ``omega_c = 0`` (harmonics
    ``-K .. K``) the frequencies of the harmonics are symmetric about zero, and since
    ``G(-w) = conj G(w)`` and ``C_{-d} = conj C_d`` the matrix satisfies ``M = J conj(M) J``
    (J reverses the harmonics). Then ``R = (I - iJ) M (I + iJ) / 2`` is real and similar to M,
    and its real eigenvalues are real to the last bit: no tolerance is needed to tell a
    period-doubling solution from a nearby complex pair.
    """
    J = hs.mirror()
    mj = m[:, J]
    r = 0.5 * (m + 1j * mj - 1j * m[J, :] + mj[J, :])
    lam = np.linalg.eigvals(np.ascontiguousarray(r.real))
    real_pos = lam[(lam.imag == 0) & (lam.real > 0)].real
    return float(real_pos.max()) if real_pos.size else None


def lobes_multifrequency(
    problem: StabilityProblem,
    omega_spindle: np.ndarray,
    max_depth: float,
    options=None,
    progress: Progress | None = None,
) -> StabilityLobes:
    """Stability boundary by the multi-frequency solution (Merdol & Altintas 2004).

    Parameters
    ----------
    problem : StabilityProblem
        The stability problem; a measured FRF in it is used instead of the modes.
    omega_spindle : ndarray
        Spindle speeds [rad/s].
    max_depth : float
        Largest axial depth searched [m].
    options : LobeOptions, optional
        ``options.harmonics``: highest Fourier order of the directional matrix kept (None: all).
    progress : callable, optional
        Called with the fraction done after each speed; may raise ``Cancelled``.

    Returns
    -------
    StabilityLobes
        Smallest critical depth per speed with its dominant chatter frequency and the kind of
        bifurcation (``"flip"`` at period doubling, ``"hopf"`` otherwise).
    """
    t0 = time.perf_counter()
    omega = check_speeds(omega_spindle, max_depth)
    harmonics = getattr(options, "harmonics", None)
    if harmonics is not None and (int(harmonics) != harmonics or harmonics < 0):
        raise InvalidInputError("harmonics", harmonics, "an integer >= 0 or null")
    rec = receptance_of(problem)
    if rec.measured:
        spacing = np.diff(rec.grid)
        min_step = float(np.median(spacing))
    else:
        min_step = float(np.min(rec.zeta * rec.omega_n)) * 2 / _STEPS_PER_BANDWIDTH
    top = WINDOW * float(np.max(rec.omega_n)) if not rec.measured else rec.band
    slowest = top / K_MAX / (problem.flutes if problem.uniform_pitch else 1)
    if np.min(omega) < slowest:
        raise InvalidInputError(
            "spindle_speed_rpm.start", float(np.min(omega) * 30 / np.pi),
            f"at least {slowest * 30 / np.pi:.0f} rpm for multifrequency with these modes (below, the "
            f"harmonics exceed {K_MAX} per side); use zoa or sdm at lower speeds",
        )
    K_t = float(problem.K_t)
    depth = np.full(omega.size, np.inf)
    freq = np.full(omega.size, np.nan)
    kinds = [""] * omega.size
    if progress is not None:
        progress(0.0)
    for i, w in enumerate(omega):
        hs = harmonic_system(problem, rec, float(w), harmonics)
        half = hs.omega_p / 2
        grid = folded_grid(rec.grid, hs.omega_p, max_points=max(_MIN_POINTS, int(np.ceil(half / min_step))))
        hs0 = None if problem.uniform_pitch else harmonic_system(problem, rec, float(w), harmonics, True)
        found = _speed_roots(hs, grid, K_t, max_depth, symmetry_frequency(problem, float(w)), hs0)
        if found is not None:
            depth[i], freq[i], kinds[i] = found
        if progress is not None:
            progress((i + 1) / omega.size)
    order = np.arange(omega.size)
    return _finish("multifrequency", omega, order, depth, freq, kinds, max_depth, t0, None, None)
