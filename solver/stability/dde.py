"""The periodic delay-differential form shared by the time-domain stability methods.

In modal coordinates q (one per mode, unit modal mass scaling m_j = k_j / wn_j^2) the milling
equations of Altintas (Manufacturing Automation, 2nd ed., sec. 3.6) with the regenerative chip of
every flute read

    q'' + C q' + K q = M^-1 D F,    F = b sum_j g_j K_t u_j v_j^T (r(t) - r(t - tau_j)) + F_pd,

with r = D^T q the relative tool-workpiece displacement in the x-y plane, u_j, v_j the force and
chip directions of flute j and F_pd = -C_pd b sum_j g_j n_j n_j^T r' / V the indentation process
damping. Because only the two-dimensional r enters the cutting force, the map is written with the
thin SVD D = U_p S_p V_p^T (p = rank of D <= 2) in the reduced coordinates w = U_p^T q: with the
state x = [Omega q; q'] (positions scaled by the natural frequencies, so that every block of A0
has the size of the frequencies and the exponentials stay well conditioned)

    x'(t) = A0 x + b E [W(t) (L x(t) - L x(t - tau_d)) + P(t) Lv x(t)],

where A0 is block diagonal (one 2 x 2 block per mode), E (2n x p) is the force input, L, Lv
(p x 2n) read the delayed coordinates and their rates, and W(t), P(t) (p x p) are the reduced
directional matrices of the regenerative and the process damping force per unit depth. Only the
p coordinates w are delayed, so the discrete map carries p numbers per history step: its state has
2n + p H entries, not 2n (H + 1).

Time: one principal period is one tooth pass for uniform pitch (one delay) and one revolution for
variable pitch (one delay group per flute); ``discretization`` steps per tooth pass.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import ConvergenceError, InvalidInputError
from ..kernels import discretization, floquet, linalg
from ..kernels.status import OVERFLOW, QR_FAILED, SINGULAR
from ..results import StabilityLobes
from .problem import Progress, StabilityProblem
from .tracer import Multiplier, chatter_frequency, check_speeds, spectral_map, trace_boundary

#: largest number of axial slices chosen automatically for a helical cutter
MAX_AUTO_SLICES = 40


@dataclass(frozen=True)
class PeriodicDDE:
    """The discretized periodic DDE of one stability problem (speed independent parts).

    Parameters
    ----------
    n, p : int
        Number of modes and of delayed (reduced) coordinates.
    A0 : ndarray, shape (2n, 2n)
        Constant part in the scaled state [1/s].
    E : ndarray, shape (2n, p)
        Force input per unit reduced force [1/(kg s)] (scaled by 1/omega_ref).
    L, Lv : ndarray, shape (p, 2n)
        Read the delayed coordinates and their rates from the state (scaled by omega_ref).
    reduce : ndarray, shape (p, 2)
        S_p V_p^T: a 2 x 2 directional matrix W becomes reduce @ W @ reduce.T.
    omega_n, zeta, stiffness : ndarray, shape (n,)
        Modes [rad/s], [-], [N/m].
    gain : ndarray, shape (n,)
        In-plane length of each mode direction [-].
    flute_angles : ndarray
        Flute positions [rad].
    group : ndarray of int
        Delay group of each flute.
    group_pitch : ndarray
        Angle before the flutes of each delay group [rad].
    period_angle : float
        Rotation angle of one principal period [rad].
    steps : int
        Steps per principal period.
    kdel, fdel : ndarray
        Delay of each group in steps: kdel + fdel, 0 <= fdel < 1.
    hist_len : int
        History samples kept in the state.
    entry, exit, kr, K_t : float
        Immersion [rad], K_r / K_t [-], K_t [N/m^2].
    helix_lag_per_depth : float
        Angular lag of the flute per unit height, 2 tan(helix) / D [rad/m].
    slices : int
        Axial slices.
    process_damping : float
        C [N/m].
    diameter : float
        Cutter diameter [m].
    """

    n: int
    p: int
    A0: np.ndarray
    E: np.ndarray
    L: np.ndarray
    Lv: np.ndarray
    reduce: np.ndarray
    omega_n: np.ndarray
    zeta: np.ndarray
    stiffness: np.ndarray
    gain: np.ndarray
    flute_angles: np.ndarray
    group: np.ndarray
    group_pitch: np.ndarray
    period_angle: float
    steps: int
    kdel: np.ndarray
    fdel: np.ndarray
    hist_len: int
    entry: float
    exit: float
    kr: float
    K_t: float
    helix_lag_per_depth: float
    slices: int
    process_damping: float
    diameter: float

    @property
    def state_size(self) -> int:
        """Size of the discrete map's state, 2n + p H."""
        return 2 * self.n + self.p * self.hist_len

    @property
    def depth_dependent(self) -> bool:
        """True when the directional matrices depend on the depth (helical flutes)."""
        return self.helix_lag_per_depth > 0.0 and self.slices > 1

    def delays(self, cut: np.ndarray) -> tuple:
        """The ``delays`` tuple of :mod:`solver.kernels.floquet` with the cutting steps ``cut``."""
        return cut, self.kdel, self.fdel, self.L, self.hist_len

    def period(self, omega_spindle: float) -> float:
        """Principal period [s] at spindle speed ``omega_spindle`` [rad/s]."""
        return self.period_angle / omega_spindle

    def directional(self, depth: float, averaged: bool) -> "Directional":
        """Reduced directional matrices per unit depth at ``depth`` [m].

        ``averaged``: means over each step (semi-discretization); otherwise samples at the step
        starts (full-discretization).
        """
        ns = self.slices
        lag = self.helix_lag_per_depth * depth * (np.arange(ns) + 0.5) / ns
        weights = np.full(ns, 1.0 / ns)
        nd = self.group_pitch.size
        Wxy = np.empty((self.steps, nd, 2, 2))
        Pxy = np.empty((self.steps, 2, 2))
        discretization.directional_factors(
            0.0, self.period_angle / self.steps, self.steps, averaged, self.flute_angles,
            self.group, lag, weights, self.entry, self.exit, self.kr, Wxy, Pxy,
        )
        R = self.reduce
        Wd = np.ascontiguousarray(self.K_t * np.einsum("ia,kdab,jb->kdij", R, Wxy, R))
        Pn = np.ascontiguousarray(np.einsum("ia,kab,jb->kij", R, Pxy, R))
        Wc = np.ascontiguousarray(Wd.sum(axis=1))
        cut = np.abs(Wxy).sum(axis=(1, 2, 3)) + np.abs(Pxy).sum(axis=(1, 2)) > 0.0
        return Directional(Wc=Wc, Pn=Pn, Wd=Wd, cut=cut)

    def damping_matrix(self, directional: "Directional", omega_spindle: float) -> np.ndarray:
        """Reduced process damping matrices per unit depth, -C / V sum g n n^T [N s/m^2]."""
        if self.process_damping <= 0.0:
            return np.zeros_like(directional.Pn)
        V = omega_spindle * self.diameter / 2.0
        return np.ascontiguousarray(-self.process_damping / V * directional.Pn)

    def step_integrals(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """exp(A0 dt) and Psi_j = int_0^dt exp(A0 (dt - s)) E (s/dt)^j ds, j = 0..3.

        A0 is block diagonal, so each mode's 2 x 2 block is integrated on its own (one 6 x 6
        exponential of the augmented chain per mode): the cost is linear in the number of modes.
        """
        n = self.n
        Phi0 = np.zeros((2 * n, 2 * n))
        Psi = np.zeros((4, 2 * n, self.p))
        aug = np.zeros((6, 6))
        ex = np.empty((6, 6))
        for j in range(n):
            idx = [j, n + j]
            aug[:, :] = 0.0
            aug[:2, :2] = self.A0[np.ix_(idx, idx)] * dt
            aug[1, 2] = dt  # unit input into the velocity row
            aug[2, 3] = aug[3, 4] = aug[4, 5] = 1.0
            linalg.expm(aug, ex)
            Phi0[np.ix_(idx, idx)] = ex[:2, :2]
            fact = (1.0, 1.0, 2.0, 6.0)  # block (1, 2 + j) is Psi_j / j!
            for q in range(4):
                Psi[q, idx, :] = fact[q] * np.outer(ex[:2, 2 + q], self.E[n + j])
        return Phi0, Psi

    def dominant_mode(self, xvec: np.ndarray) -> int:
        """Index of the mode with the largest in-plane amplitude in a state vector ``xvec``."""
        n = self.n
        q = np.abs(xvec[:n]) / self.omega_n
        v = np.abs(xvec[n:2 * n]) / self.omega_n
        return int(np.argmax(self.gain * np.hypot(q, v)))


@dataclass(frozen=True)
class Directional:
    """Reduced directional matrices per unit depth on the step grid.

    Wc (M, p, p): regenerative, all flutes [N/m^2]; Pn (M, p, p): sum of g n n^T [-];
    Wd (M, groups, p, p): regenerative by delay group [N/m^2]; cut (M,): a flute is in the cut.
    """

    Wc: np.ndarray
    Pn: np.ndarray
    Wd: np.ndarray
    cut: np.ndarray

    @property
    def cut_at_either_end(self) -> np.ndarray:
        """Steps with a flute in the cut at their start or their end: with coefficients
        interpolated between the step ends (full-discretization) these couple to the delay."""
        return self.cut | np.roll(self.cut, -1)


def default_slices(problem: StabilityProblem, discretization: int, max_depth: float) -> int:
    """Axial slices for a helical cutter: the flute lag across one slice at ``max_depth`` stays
    below one step angle, so the slicing error is of the order of the time discretization's."""
    if problem.helix <= 0.0:
        return 1
    lag = 2.0 * max_depth * math.tan(problem.helix) / problem.diameter
    step = 2.0 * np.pi / (problem.flutes * discretization)
    return int(min(max(math.ceil(lag / step), 4), MAX_AUTO_SLICES))


def build_dde(
    problem: StabilityProblem,
    discretization: int,
    axial_slices: int | None = None,
    max_depth: float = 0.01,
) -> PeriodicDDE:
    """The periodic DDE of ``problem`` with ``discretization`` steps per tooth pass.

    Parameters
    ----------
    problem : StabilityProblem
        Modes, flutes, immersion and cutting coefficients.
    discretization : int
        Steps per (mean) tooth period [-], at least 4.
    axial_slices : int, optional
        Axial slices of a helical cutter; None chooses from the helix and ``max_depth``.
    max_depth : float
        Largest depth that will be analysed [m] (sets the automatic slice count).

    Returns
    -------
    PeriodicDDE
    """
    if int(discretization) < 4:
        raise InvalidInputError("discretization", discretization, "an integer >= 4")
    m = int(discretization)
    modes, D = problem.modes_xy
    if modes.count == 0:
        raise InvalidInputError(
            "system.machine.modes", [], "at least one mode with an in-plane direction "
            "(time-domain methods need modal parameters)"
        )
    if axial_slices is not None and int(axial_slices) < 1:
        raise InvalidInputError("axial_slices", axial_slices, "an integer >= 1")
    n = modes.count
    U, s, Vt = np.linalg.svd(D, full_matrices=False)
    p = int(np.sum(s > 1e-12 * s[0]))
    U, s, Vt = U[:, :p], s[:p], Vt[:p]
    wn = modes.omega_n
    mass = modes.mass
    w_ref = float(np.exp(np.mean(np.log(wn))))
    A0 = np.zeros((2 * n, 2 * n))
    idx = np.arange(n)
    A0[idx, n + idx] = wn
    A0[n + idx, idx] = -wn
    A0[n + idx, n + idx] = -2.0 * modes.zeta * wn
    E = np.zeros((2 * n, p))
    E[n:] = U / (mass[:, None] * w_ref)
    L = np.zeros((p, 2 * n))
    L[:, :n] = w_ref * (U / wn[:, None]).T
    Lv = np.zeros((p, 2 * n))
    Lv[:, n:] = w_ref * U.T
    reduce = s[:, None] * Vt

    N = problem.flutes
    if problem.uniform_pitch:
        group = np.zeros(N, dtype=np.int64)
        group_pitch = np.array([2.0 * np.pi / N])
        period_angle = 2.0 * np.pi / N
        steps = m
    else:
        group = np.arange(N, dtype=np.int64)
        group_pitch = np.roll(np.asarray(problem.pitch, dtype=float), 1)  # angle before flute j
        period_angle = 2.0 * np.pi
        steps = N * m
    dtheta = period_angle / steps
    r = group_pitch / dtheta
    kdel = np.floor(r + 1e-9).astype(np.int64)
    fdel = r - kdel
    fdel[fdel < 1e-9] = 0.0
    if np.any(kdel < 1):
        raise InvalidInputError(
            "discretization", discretization,
            f"at least {int(np.ceil(dtheta * m / group_pitch.min()))} so that the smallest pitch "
            "spans one time step",
        )
    hist_len = int(np.max(kdel + (fdel > 0)))
    if axial_slices is None:
        slices = default_slices(problem, m, max_depth)
    else:
        slices = int(axial_slices) if problem.helix > 0.0 else 1
    return PeriodicDDE(
        n=n, p=p, A0=A0, E=E, L=np.ascontiguousarray(L), Lv=np.ascontiguousarray(Lv),
        reduce=reduce, omega_n=wn.copy(), zeta=modes.zeta.copy(), stiffness=modes.stiffness.copy(),
        gain=np.linalg.norm(D, axis=1), flute_angles=np.asarray(problem.flute_angles, dtype=float),
        group=group, group_pitch=group_pitch, period_angle=period_angle, steps=steps,
        kdel=kdel, fdel=fdel, hist_len=hist_len, entry=float(problem.entry),
        exit=float(problem.exit), kr=float(problem.K_r / problem.K_t), K_t=float(problem.K_t),
        helix_lag_per_depth=2.0 * math.tan(problem.helix) / problem.diameter, slices=slices,
        process_damping=float(problem.process_damping), diameter=float(problem.diameter),
    )


@dataclass
class StepMaps:
    """The discrete one-period map as its step matrices (see :mod:`solver.kernels.floquet`)."""

    P: np.ndarray
    R0: np.ndarray
    R1: np.ndarray
    Rp: np.ndarray
    cut: np.ndarray
    use_rp: bool
    dde: PeriodicDDE

    def run(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One period of the map from the state ``v``: the end state and the delayed coordinates
        along the way, ``buf`` (H + M, p) with the history first."""
        d = self.dde
        out = np.empty(d.state_size)
        buf = np.empty((d.hist_len + d.steps, d.p))
        floquet.monodromy_apply(self.kernel_map(), d.delays(self.cut),
                                np.ascontiguousarray(v, dtype=float), out, buf)
        return out, buf

    def kernel_map(self) -> tuple:
        """The map as the ``dense`` tuple of :mod:`solver.kernels.floquet`."""
        return self.P, self.R0, self.R1, self.Rp, self.use_rp

    def apply(self, v: np.ndarray) -> np.ndarray:
        """The map applied to a state vector."""
        return self.run(v)[0]

    def dense(self) -> np.ndarray:
        """The monodromy matrix itself (for checks: it costs one map per state entry)."""
        N = self.dde.state_size
        eye = np.eye(N)
        return np.column_stack([self.apply(eye[:, j]) for j in range(N)])


def empty_step_maps(dde: PeriodicDDE) -> StepMaps:
    """Allocated, unfilled step matrices of ``dde``."""
    M, n2, p, nd = dde.steps, 2 * dde.n, dde.p, dde.group_pitch.size
    return StepMaps(
        P=np.empty((M, n2, n2)), R0=np.zeros((M, nd, n2, p)), R1=np.zeros((M, nd, n2, p)),
        Rp=np.zeros((M, n2, p)), cut=np.zeros(M, dtype=np.bool_), use_rp=False, dde=dde,
    )


class FloquetEngine(ABC):
    """Dominant Floquet multiplier of the discrete map of one method, speed by speed.

    Subclasses fill the step matrices for a depth (:meth:`assemble`); the dominant multiplier
    comes from Arnoldi on the map's action, warm-started from the previous evaluation's
    dominant vector (neighbouring depths and speeds have nearly the same one). A subclass whose
    map is not held as dense step matrices also overrides :meth:`arnoldi` and :meth:`run`.

    Parameters
    ----------
    dde : PeriodicDDE
        The problem's periodic DDE.
    krylov_dim : int
        Arnoldi subspace dimension.
    tol : float
        Relative residual of the dominant Ritz pair [-].
    max_restarts : int
        Arnoldi restarts before the best estimate is accepted.
    """

    averaged = True

    def __init__(self, dde: PeriodicDDE, krylov_dim: int = 24, tol: float = 1e-9,
                 max_restarts: int = 40):
        self.dde = dde
        self.maps = empty_step_maps(dde)
        self.krylov_dim = int(krylov_dim)
        self.tol = float(tol)
        self.max_restarts = int(max_restarts)
        self.v0 = np.zeros(dde.state_size)
        self._out = np.empty(4)
        self._xvec = np.empty(dde.state_size, dtype=np.complex128)
        self._fixed = None if dde.depth_dependent else dde.directional(0.0, self.averaged)
        self.omega = math.nan
        self.dt = math.nan

    def set_speed(self, omega_spindle: float) -> None:
        """Prepare the depth-independent parts at spindle speed ``omega_spindle`` [rad/s]."""
        self.omega = float(omega_spindle)
        self.dt = self.dde.period(self.omega) / self.dde.steps
        if self._fixed is not None:
            self._fixed_damping = self.dde.damping_matrix(self._fixed, self.omega)
        self.prepare()

    def prepare(self) -> None:
        """Speed-dependent precomputation (subclasses)."""

    def cutting(self, depth: float) -> tuple[Directional, np.ndarray]:
        """Directional matrices and reduced process damping matrices at ``depth`` [m] and the
        current speed (computed once per speed when they do not depend on the depth)."""
        if self._fixed is not None:
            return self._fixed, self._fixed_damping
        d = self.dde.directional(depth, self.averaged)
        return d, self.dde.damping_matrix(d, self.omega)

    def check_assembly(self, status: int, depth: float) -> None:
        """Raise if a kernel could not assemble the step matrices."""
        if status == SINGULAR:
            raise ConvergenceError(
                f"the implicit step of the full-discretization is singular at depth {depth:g} m, "
                f"speed {self.omega:g} rad/s: increase the discretization"
            )

    @abstractmethod
    def assemble(self, depth: float) -> None:
        """Fill the step matrices at ``depth`` [m] and the current speed."""

    def arnoldi(self, dim: int) -> int:
        """Arnoldi with a ``dim``-vector subspace on the assembled map: fills ``_out``,
        ``_xvec``, ``v0``; returns the status."""
        m = self.maps
        d = self.dde
        return floquet.arnoldi_dominant(m.kernel_map(), d.delays(m.cut), self.v0, dim, self.tol,
                                        self.max_restarts, self._out, self._xvec)

    def _failed(self, status: int) -> bool:
        # an estimate short of the tolerance is kept if its residual still bounds the error of
        # rho well below the tracer's accuracy; beyond that the result would be a guess
        if status == OVERFLOW:
            return False
        return status == QR_FAILED or not np.isfinite(self._out[0]) or self._out[3] > 1e-5

    def run(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One period of the assembled map from ``v`` (see :meth:`StepMaps.run`)."""
        return self.maps.run(v)

    def apply(self, v: np.ndarray) -> np.ndarray:
        """The assembled one-period map applied to a state vector."""
        return self.run(v)[0]

    def multiplier(self, depth: float) -> Multiplier:
        """Dominant multiplier at ``depth`` [m] and the current speed."""
        self.assemble(float(depth))
        st = self.arnoldi(self.krylov_dim)
        if self._failed(st):
            # many lightly damped modes crowd the multipliers near the dominant one; a subspace
            # twice as large separates them (warm-started from the best Ritz vector so far)
            st = self.arnoldi(min(2 * self.krylov_dim, self.dde.state_size))
        if st == OVERFLOW:
            return Multiplier(math.inf, complex(math.inf, 0.0), self._xvec.copy())
        if self._failed(st):
            raise ConvergenceError(
                f"the eigenvalues of the monodromy map did not converge at depth {depth:g} m, "
                f"speed {self.omega:g} rad/s"
            )
        return Multiplier(float(self._out[0]), complex(self._out[1], self._out[2]), self._xvec.copy())

    def radius_at(self, omega_spindle: np.ndarray):
        """For the tracer: speed index -> depth function at that speed."""

        def at(i: int):
            self.set_speed(omega_spindle[i])
            return self.multiplier

        return at

    def record(self, v: np.ndarray) -> np.ndarray:
        """Delayed coordinates w_k (M, p) along one period of the map started from real ``v``."""
        return self.run(v)[1][self.dde.hist_len:].copy()

    def vibration_frequency(self, depth: float, mult: Multiplier) -> float:
        """Frequency [Hz] of the dominant harmonic of the Floquet solution of ``mult``.

        The Floquet solution w(t) = mu^(t/T) p(t), p T-periodic, is followed over one principal
        period from the multiplier's vector (real and imaginary parts separately: the map is
        real), p is recovered by removing mu^(t/T), and the harmonic k with the largest
        relative-displacement amplitude in its DFT gives f = |arg mu / (2 pi) + k| / T. This
        picks the right member of the family (arg mu + 2 pi k) / (2 pi T) where the mode alone
        cannot (two aliases a tooth frequency apart on either side of the mode).
        """
        d = self.dde
        T = d.period(self.omega)
        fallback = chatter_frequency(mult.mu, T, self.mode_freq(mult.xvec))
        if not (np.isfinite(mult.rho) and mult.rho > 0 and np.all(np.isfinite(mult.xvec))):
            return fallback
        if fallback * T >= 0.4 * d.steps:
            return fallback  # the dominant mode is near the sampling's Nyquist limit: aliased
        self.assemble(depth)
        w = self.record(mult.xvec.real) + 1j * self.record(mult.xvec.imag)
        M = d.steps
        theta = math.atan2(mult.mu.imag, mult.mu.real)
        k = np.arange(M)
        pk = w * (mult.rho ** (-k / M) * np.exp(-1j * theta * k / M))[:, None]
        r = pk @ d.reduce  # relative displacement (x, y), up to a common scale
        energy = np.sum(np.abs(np.fft.fft(r, axis=0)) ** 2, axis=1)
        if not np.all(np.isfinite(energy)) or energy.max() <= 0.0:
            return fallback
        h = int(np.argmax(energy))
        h = h if h < (M + 1) // 2 else h - M
        return abs(theta / (2 * math.pi) + h) / T

    def mode_freq(self, xvec: np.ndarray) -> float:
        """Damped natural frequency [Hz] of the mode dominating the Floquet vector ``xvec``."""
        j = self.dde.dominant_mode(xvec)
        return float(self.dde.omega_n[j] * math.sqrt(1.0 - self.dde.zeta[j] ** 2) / (2 * math.pi))


def time_domain_lobes(
    method: str,
    problem: StabilityProblem,
    omega_spindle: np.ndarray,
    max_depth: float,
    options,
    progress: Progress | None,
    make_engine: Callable[[PeriodicDDE], FloquetEngine],
) -> StabilityLobes:
    """The lobe-method contract for every :class:`FloquetEngine` (sdm, fdm, krylov).

    Validates the speeds, builds the periodic DDE, traces the boundary with the engine that
    ``make_engine`` builds on it (and the spectral map if ``options.spectral_map_depths``), and
    packages the result as ``method``.
    """
    t0 = time.perf_counter()
    omega = check_speeds(omega_spindle, max_depth)
    dde = build_dde(problem, options.discretization, options.axial_slices, max_depth)
    engine = make_engine(dde)
    first, second = progress, None
    if progress is not None and options.spectral_map_depths is not None:
        # the map costs about as much as the boundary: half of the progress each
        def first(x):
            progress(0.5 * x)

        def second(x):
            progress(0.5 + 0.5 * x)

    b = trace_boundary(engine.radius_at(omega), omega, max_depth, engine.vibration_frequency,
                       first)
    smap = None
    if options.spectral_map_depths is not None:
        smap = spectral_map(engine.radius_at(omega), omega, max_depth, options.spectral_map_depths,
                            second)
    return StabilityLobes(
        method=method, omega_spindle=omega.copy(), depth_limit=b.depth, chatter_freq=b.chatter_freq,
        bifurcation=b.bifurcation, elapsed=time.perf_counter() - t0, spectral_map=smap,
    )
