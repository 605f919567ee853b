"""Linear multi-body model of the machine: rigid bodies in a tree, joined by spring-damper joints.

Seed paper section 3.2: the machine is cutter, tool holder, two spindle segments, headstock,
x-slide and a frame moving in y on the fixed base; the free coupling parameters (joint stiffness
and damping) are identified by least squares from FRFs measured at several points. Here every body
has six small-motion coordinates q = (u, θ) at its centre of mass; a joint at point p couples the
relative motion of child and parent at p through a diagonal 6x6 stiffness and damping (three
translations, three rotations, global axes). Joint points and body centres move with the machine
axes, so the rotational lever arms, and with them the dynamics, change with the axis positions.

The equations of motion of the linearised tree are M q̈ + C q̇ + K q = Tᵀ F with constant M (no
rotation of the bodies about their nominal pose), which is eq. (1) of the seed paper at a fixed
axis position with f_I dropped (no gyroscopic terms; spindle speed effects are not modelled).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np
from scipy.linalg import eig, qr
from scipy.optimize import least_squares

from ..errors import InvalidInputError
from ..model import ModalSet

_AX = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Body:
    """A rigid body.

    Parameters
    ----------
    name : str
    mass : float
        [kg].
    inertia : tuple of 3 float
        Principal moments of inertia about the centre, along x, y, z [kg m²].
    center : tuple of 3 float
        Centre of mass at the home position of the axes [m].
    moves_with : tuple of str
        Machine axes (``"x"``, ``"y"``, ``"z"``) that carry the body.
    """

    name: str
    mass: float
    inertia: tuple[float, float, float]
    center: tuple[float, float, float]
    moves_with: tuple[str, ...] = ()


@dataclass(frozen=True)
class Joint:
    """A linear spring-damper joint between a parent body (None: the fixed base) and a child.

    Parameters
    ----------
    name : str
    parent : str or None
    child : str
    point : tuple of 3 float
        Joint location at the home position [m].
    stiffness : tuple of 6 float
        Translational [N/m] (x, y, z) and rotational [N m/rad] (about x, y, z) stiffness.
    damping : tuple of 6 float
        Viscous damping [N s/m], [N m s/rad].
    moves_with : tuple of str
        Axes that carry the joint point (a guide carriage moves with the slide it belongs to).
    """

    name: str
    parent: str | None
    child: str
    point: tuple[float, float, float]
    stiffness: tuple[float, ...]
    damping: tuple[float, ...]
    moves_with: tuple[str, ...] = ()


@dataclass(frozen=True)
class Matrices:
    """Assembled M, C, K [SI] of a model at one set of axis positions."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray


@dataclass(frozen=True)
class MeasuredPointFrf:
    """A receptance measured on the machine, used to identify joint parameters.

    Parameters
    ----------
    body : str
        Body carrying the measurement point.
    point : tuple of 3 float
        Point at the home position (moves with the body) [m].
    excitation, response : str
        ``"x"``, ``"y"`` or ``"z"``.
    freq : ndarray
        [Hz].
    receptance : ndarray of complex
        [m/N].
    positions : dict of str to float
        Axis positions during the measurement [m].
    """

    body: str
    point: tuple[float, float, float]
    excitation: str
    response: str
    freq: np.ndarray
    receptance: np.ndarray
    positions: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class JointFit:
    """Result of :func:`identify_joints`.

    Parameters
    ----------
    model : MultibodyModel
        The model with the identified parameters.
    values : dict of str to float
        Identified value of each free parameter (``"joint.k3"`` / ``"joint.c0"``) [SI].
    initial_cost, final_cost : float
        RMS of the log-magnitude and phase residuals before and after [-].
    evaluations : int
    log_sd : dict of str to float
        Standard deviation of the natural log of each identified value (about its relative
        standard deviation when small) from the Jacobian at the solution, s² (JᵀJ)⁻¹ with s² the
        residual variance; inf when the measurements do not determine the parameters (JᵀJ
        singular) [-].
    converged : bool
        False when the search stopped at its evaluation limit (``max_evaluations``) before a
        convergence test held: the values are the last iterate's, not a minimum.
    """

    model: "MultibodyModel"
    values: dict[str, float]
    initial_cost: float
    final_cost: float
    evaluations: int
    log_sd: dict[str, float] = field(default_factory=dict)
    converged: bool = True


@dataclass(frozen=True)
class ParameterSelection:
    """Result of :func:`identifiable_parameters`.

    Parameters
    ----------
    free : list of str
        The identifiable subset, in the order of the candidates.
    held : list of str
        The other candidates, in their order.
    pivots : dict of str to float
        Each candidate's pivot |R_jj| of the column-pivoted QR, as a fraction of the largest, in
        pivot order; 0 for the candidates past the numerical rank [-].
    """

    free: list[str]
    held: list[str]
    pivots: dict[str, float]


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])


def _shift(moves_with: Sequence[str], positions: dict[str, float]) -> np.ndarray:
    s = np.zeros(3)
    for a in moves_with:
        s[_AX[a]] += positions.get(a, 0.0)
    return s


@dataclass(frozen=True)
class MultibodyModel:
    """A tree of rigid bodies and joints.

    Parameters
    ----------
    bodies : tuple of Body
    joints : tuple of Joint
        Exactly one joint per body, naming it as child (the tree's edges).
    """

    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]

    def __post_init__(self):
        names = [b.name for b in self.bodies]
        if len(set(names)) != len(names):
            raise InvalidInputError("bodies", names, "unique body names")
        children = [j.child for j in self.joints]
        if sorted(children) != sorted(names):
            raise InvalidInputError("joints", children, "one joint per body, naming it as child")
        for j in self.joints:
            if j.parent is not None and j.parent not in names:
                raise InvalidInputError(f"joints.{j.name}.parent", j.parent, f"a body ({', '.join(names)}) or None")
            if len(j.stiffness) != 6 or len(j.damping) != 6 or min(j.stiffness) <= 0 or min(j.damping) < 0:
                raise InvalidInputError(f"joints.{j.name}", (j.stiffness, j.damping),
                                        "6 stiffnesses > 0 and 6 dampings >= 0")
        for b in self.bodies:
            if b.mass <= 0 or min(b.inertia) <= 0:
                raise InvalidInputError(f"bodies.{b.name}", (b.mass, b.inertia), "mass and inertias > 0")
        # a tree: following parents from any body reaches the base without a cycle
        parent = {j.child: j.parent for j in self.joints}
        for n in names:
            seen = set()
            while n is not None:
                if n in seen:
                    raise InvalidInputError("joints", n, "a tree (no closed loop)")
                seen.add(n)
                n = parent[n]

    @property
    def ndof(self) -> int:
        """Number of coordinates (6 per body)."""
        return 6 * len(self.bodies)

    def _index(self, name: str) -> int:
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise InvalidInputError("body", name, "one of " + ", ".join(b.name for b in self.bodies))

    def point_map(self, body: str, point: Sequence[float], positions: dict[str, float] | None = None) -> np.ndarray:
        """Matrix T (3 x ndof) giving the displacement of ``point`` of ``body`` from q [m per unit q]."""
        positions = positions or {}
        i = self._index(body)
        b = self.bodies[i]
        r = np.asarray(point, float) + _shift(b.moves_with, positions) - (np.asarray(b.center, float) + _shift(b.moves_with, positions))
        T = np.zeros((3, self.ndof))
        T[:, 6 * i: 6 * i + 3] = np.eye(3)
        T[:, 6 * i + 3: 6 * i + 6] = -_skew(r)
        return T

    def assemble(self, positions: dict[str, float] | None = None) -> Matrices:
        """M, C, K at the given axis positions [m].

        Notes
        -----
        A joint contributes Bᵀ diag(k) B with B (6 x ndof) the relative displacement and rotation
        of child and parent at the joint point, B = B_child(p) - B_parent(p).
        """
        positions = positions or {}
        n = self.ndof
        M = np.zeros((n, n))
        for i, b in enumerate(self.bodies):
            M[6 * i: 6 * i + 3, 6 * i: 6 * i + 3] = b.mass * np.eye(3)
            M[6 * i + 3: 6 * i + 6, 6 * i + 3: 6 * i + 6] = np.diag(b.inertia)
        K = np.zeros((n, n))
        C = np.zeros((n, n))
        for j in self.joints:
            p = np.asarray(j.point, float) + _shift(j.moves_with, positions)
            B = self._joint_map(j.child, p, positions)
            if j.parent is not None:
                B = B - self._joint_map(j.parent, p, positions)
            K += B.T @ np.diag(j.stiffness) @ B
            C += B.T @ np.diag(j.damping) @ B
        return Matrices(M, C, K)

    def _joint_map(self, body: str, p: np.ndarray, positions) -> np.ndarray:
        i = self._index(body)
        b = self.bodies[i]
        r = p - (np.asarray(b.center, float) + _shift(b.moves_with, positions))
        B = np.zeros((6, self.ndof))
        B[:3, 6 * i: 6 * i + 3] = np.eye(3)
        B[:3, 6 * i + 3: 6 * i + 6] = -_skew(r)
        B[3:, 6 * i + 3: 6 * i + 6] = np.eye(3)
        return B

    def frf(self, body: str, point, freq: np.ndarray, positions: dict[str, float] | None = None) -> np.ndarray:
        """Receptance matrix (3 x 3) at ``point`` of ``body`` (force and response at that point).

        Returns
        -------
        ndarray, shape (len(freq), 3, 3)
            [m/N], indexed [frequency, response, excitation].
        """
        mats = self.assemble(positions)
        T = self.point_map(body, point, positions)
        w = 2 * np.pi * np.asarray(freq, dtype=float)[:, None, None]
        D = mats.K - w**2 * mats.M + 1j * w * mats.C
        return T @ np.linalg.solve(D, np.broadcast_to(T.T.astype(complex), (w.shape[0], *T.T.shape)))

    def modes(self, body: str, point, positions: dict[str, float] | None = None, f_max: float = 10000.0,
              min_compliance_fraction: float = 1e-3) -> ModalSet:
        """Modes seen at a point in system-spec form (d dᵀ / (k (1 - r² + 2iζr))).

        Parameters
        ----------
        body : str
            Body carrying the point.
        point : sequence of 3 float
            The point at the home position [m].
        positions : dict of str to float, optional
            Axis positions [m].
        f_max : float
            Highest natural frequency kept [Hz].
        min_compliance_fraction : float
            A mode is kept when its static compliance at the point, 1/k, is at least this fraction
            of the largest [-].

        Returns
        -------
        ModalSet
            One mode per underdamped pole pair that passes both filters.

        Notes
        -----
        The poles λ and mode shapes φ are those of the damped system (state-space eigenproblem of
        λ² M φ + λ C φ + K φ = 0), so ω_n = |λ| and ζ = -Re λ / |λ| are exact even when the joint
        damping is far from proportional. Each pole's receptance residue at the point,
        R = (Tφ)(Tφ)ᵀ / (φᵀ (2λM + C) φ) (e.g. Ewins, *Modal Testing*, 2nd ed., sec. 2.7), equals
        -i ω_n² / (2 k ω_d) d dᵀ for a real mode; the real part of R · 2i ω_d / ω_n² is therefore
        d dᵀ / k, and its dominant eigenpair gives d and k. The imaginary part that this drops
        measures the mode's complexity; with proportional damping it is zero and the modes
        reproduce the FRF exactly. Repeated poles (x and y alike in a symmetric structure) are
        taken together, R = T Φ (Φᵀ(2λM+C)Φ)⁻¹ Φᵀ Tᵀ over a basis Φ of the eigenspace, and give as
        many modes as they have poles. Overdamped pairs (real poles) have no form with ζ < 1 and
        are left out.
        """
        mats = self.assemble(positions)
        n = self.ndof
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = -np.linalg.solve(mats.M, mats.K)
        A[n:, n:] = -np.linalg.solve(mats.M, mats.C)
        lam, vec = eig(A)
        T = self.point_map(body, point, positions)
        omega, zeta, compliance, direction = [], [], [], []
        up = np.flatnonzero(lam.imag > 0)
        up = up[np.argsort(lam[up].imag)]
        # eig returns any basis of a repeated pole's eigenspace: each cluster is taken together
        clusters: list[list[int]] = []
        for r in up:
            if clusters and abs(lam[r] - lam[clusters[-1][0]]) <= 1e-7 * abs(lam[r]):
                clusters[-1].append(r)
            else:
                clusters.append([r])
        for cl in clusters:
            lr = lam[cl].mean()
            wn, wd = abs(lr), lr.imag
            if wn / (2 * np.pi) > f_max:
                continue
            Phi = vec[:n, cl]
            Ac = Phi.T @ (2 * lr * mats.M + mats.C) @ Phi
            S = T @ Phi
            R = S @ np.linalg.solve(Ac, S.T)
            Q = (R * 2j * wd / wn**2).real
            ev, U = np.linalg.eigh(0.5 * (Q + Q.T))
            # m equal poles carry at most m real modes: the m largest eigenpairs (a single complex
            # mode's real projection may show a small second eigenvalue: its complexity, dropped)
            for k in range(3 - min(len(cl), 3), 3):
                if ev[k] <= 1e-9 * max(ev[-1], 0.0) or ev[k] <= 0:
                    continue
                d = U[:, k]
                omega.append(wn)
                zeta.append(-lr.real / wn)
                compliance.append(ev[k])
                direction.append(d if d[np.argmax(np.abs(d))] > 0 else -d)
        comp = np.array(compliance)
        keep = np.flatnonzero(comp >= min_compliance_fraction * comp.max()) if comp.size else np.zeros(0, int)
        keep = keep[np.argsort(np.array(omega)[keep])]
        return ModalSet(
            omega_n=np.array(omega)[keep], zeta=np.array(zeta)[keep], stiffness=1.0 / comp[keep],
            direction=np.array(direction).reshape(-1, 3)[keep].copy(),
        )

    def with_parameters(self, values: dict[str, float]) -> "MultibodyModel":
        """A copy with joint parameters replaced: keys ``"joint.k<i>"`` or ``"joint.c<i>"``, i in 0..5."""
        joints = list(self.joints)
        for key, v in values.items():
            name, par = key.rsplit(".", 1)
            idx = [i for i, j in enumerate(joints) if j.name == name]
            if not idx or par[0] not in "kc" or not par[1:].isdigit() or not 0 <= int(par[1:]) < 6:
                raise InvalidInputError("parameter", key, '"<joint>.k<0-5>" or "<joint>.c<0-5>" of an existing joint')
            j = joints[idx[0]]
            vec = list(j.stiffness if par[0] == "k" else j.damping)
            vec[int(par[1:])] = float(v)
            joints[idx[0]] = replace(j, **({"stiffness": tuple(vec)} if par[0] == "k" else {"damping": tuple(vec)}))
        return MultibodyModel(self.bodies, tuple(joints))

    def parameter(self, key: str) -> float:
        """Current value of a joint parameter (``"joint.k3"``)."""
        name, par = key.rsplit(".", 1)
        j = next(j for j in self.joints if j.name == name)
        return float((j.stiffness if par[0] == "k" else j.damping)[int(par[1:])])


def identify_joints(
    model: MultibodyModel, measurements: Sequence[MeasuredPointFrf], free: Sequence[str],
    max_evaluations: int | None = None,
) -> JointFit:
    """Identify free joint parameters from measured FRFs by Gauss-Newton in a trust region.

    Parameters
    ----------
    model : MultibodyModel
        Starting model (nominal parameters).
    measurements : sequence of MeasuredPointFrf
        FRFs at several points and axis positions.
    free : sequence of str
        Parameters to identify (``"joint.k3"``, ``"joint.c0"``); searched in log scale, so they
        stay positive.
    max_evaluations : int, optional
        Most evaluations of the residuals (each with its Jacobian); the search stops there and
        the result says ``converged=False``. Default ``MAX_EVALUATIONS``.

    Returns
    -------
    JointFit

    Notes
    -----
    The residual is log(H_model / H_measured) of every measurement and frequency (log-magnitude
    and phase errors), so points of different compliance weigh alike; ``scipy.optimize.least_squares``
    (method ``"trf"``, exact trust-region subproblem) minimises it over x = log(p / p_nominal)
    (seed paper section 3.3: identification by Gauss-Newton). The search starts at x = 0 with a
    trust region of radius 1, so its first step changes the parameters together by at most a
    factor e. The Gauss-Newton step from the nominal model can be far longer: Levenberg-Marquardt,
    whose first step is bounded only by 100 |x|, changed a parameter 70-fold in its first step
    on 21 parameters of :func:`seed_machine` and stalled at a cost of 0.043 for 0.025 noise,
    where this search ends at the noise in 10 evaluations.

    The Jacobian is analytical: a joint's stiffness k_i enters the dynamic stiffness D = K - ω²M
    + iωC as k_i b bᵀ, b the joint's i-th row of relative motion, so ∂H/∂k_i = -(T D⁻¹ b)(T D⁻¹
    b)ᵀ (D is complex symmetric) and ∂H/∂c_i = iω ∂H/∂k_i, from the solve that gives H. A weak
    prior, ``PRIOR_WEIGHT`` x per parameter, holds the parameters that the measurements do not
    determine near their nominal values; it moves a determined one by far less than the noise
    does. It does not make a fit of many undetermined parameters end: the search then creeps
    along the directions the data do not see, which ``max_evaluations`` stops; free the
    :func:`identifiable_parameters` instead.
    """
    if not measurements:
        raise InvalidInputError("measurements", "[]", "at least one measured FRF")
    if not free:
        raise InvalidInputError("free", "[]", "at least one free parameter")
    limit = MAX_EVALUATIONS if max_evaluations is None else int(max_evaluations)
    if limit < 1:
        raise InvalidInputError("max_evaluations", max_evaluations, "at least 1")
    _check_receptances(measurements)
    p0 = np.log([model.parameter(k) for k in free])
    state: dict[str, object] = {}

    def evaluate(x):
        if state.get("x") is None or not np.array_equal(state["x"], x):
            r, J = joint_residuals(model, measurements, free, p0 + x)
            state.update(x=np.array(x), r=np.concatenate([r, PRIOR_WEIGHT * x]),
                         J=np.vstack([J, PRIOR_WEIGHT * np.eye(len(free))]))
        return state["r"], state["J"]

    n_data = 2 * sum(m.freq.size for m in measurements)
    x0 = np.zeros(len(free))
    r0 = evaluate(x0)[0][:n_data]
    sol = least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1], method="trf",
                        tr_solver="exact", x_scale=1.0, max_nfev=limit)
    values = dict(zip(free, np.exp(p0 + sol.x)))
    fun = sol.fun[:n_data]
    n = n_data / 2
    return JointFit(
        model=model.with_parameters(values), values={k: float(v) for k, v in values.items()},
        initial_cost=float(np.sqrt(r0 @ r0 / n)), final_cost=float(np.sqrt(fun @ fun / n)),
        evaluations=int(sol.nfev), log_sd=dict(zip(free, _log_sd(evaluate(sol.x)[1][:n_data], fun))),
        converged=bool(sol.status > 0),
    )


def identifiable_parameters(
    model: MultibodyModel, measurements: Sequence[MeasuredPointFrf], candidates: Sequence[str],
    min_pivot_fraction: float | None = None, max_count: int | None = None,
) -> ParameterSelection:
    """The subset of candidate joint parameters that the measurements determine at the model.

    Parameters
    ----------
    model : MultibodyModel
        The model at which the sensitivities are taken (the nominal one).
    measurements : sequence of MeasuredPointFrf
    candidates : sequence of str
        ``"joint.k3"`` / ``"joint.c0"``.
    min_pivot_fraction : float, optional
        Keep a parameter while its pivot is at least this fraction of the largest. Default
        ``MIN_PIVOT_FRACTION``.
    max_count : int, optional
        Keep at most this many. Default ``MAX_IDENTIFIABLE``.

    Returns
    -------
    ParameterSelection

    Notes
    -----
    Subset selection by QR with column pivoting (Businger and Golub 1965; Golub and Van Loan,
    *Matrix Computations*, 4th ed., sec. 5.4.2) of the Jacobian J of the residuals of
    :func:`identify_joints` with respect to log(p) at the model, without the prior. The columns
    are relative sensitivities, comparable across stiffnesses and dampings of any unit, so J is
    not scaled further. Each pivot |R_jj| is the sensitivity of the residuals to the j-th chosen
    parameter that the parameters chosen before it do not reproduce: with a noise σ per residual,
    that parameter's log is determined to about σ / |R_jj|. Parameters are kept in pivot order
    while |R_jj| >= ``min_pivot_fraction`` |R_11| and their count is below ``max_count``; the
    least-determined kept one is then known at most 1 / ``min_pivot_fraction`` times less
    precisely than the best, and the kept columns have a condition number of that order (QR
    with column pivoting reveals the rank up to a modest factor). Pivots within
    ``PAIR_TOLERANCE`` (0.1 %) of each other, the x and y of a nearly symmetric structure, are
    kept or left out together: when the limit falls between them both are left out, unless that
    would leave none.
    """
    if not measurements:
        raise InvalidInputError("measurements", "[]", "at least one measured FRF")
    if not candidates:
        raise InvalidInputError("candidates", "[]", "at least one candidate parameter")
    frac = MIN_PIVOT_FRACTION if min_pivot_fraction is None else float(min_pivot_fraction)
    if not 0 < frac <= 1:
        raise InvalidInputError("min_pivot_fraction", min_pivot_fraction, "a fraction in (0, 1]")
    cap = MAX_IDENTIFIABLE if max_count is None else int(max_count)
    if cap < 1:
        raise InvalidInputError("max_count", max_count, "at least 1")
    _check_receptances(measurements)
    candidates = list(candidates)
    x = np.log([model.parameter(k) for k in candidates])
    _, J = joint_residuals(model, measurements, candidates, x)
    _, R, perm = qr(J, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rel = d / d[0] if d.size and d[0] > 0 else np.zeros(d.size)
    pivots = {candidates[j]: float(rel[i]) if i < rel.size else 0.0 for i, j in enumerate(perm)}
    n = 0
    while n < min(rel.size, cap) and rel[n] >= frac:
        n += 1
    # a pivot equal to the first one left out (its mirror in a symmetric structure) goes with it
    while 1 < n < rel.size and abs(rel[n] - rel[n - 1]) <= PAIR_TOLERANCE * rel[n - 1]:
        n -= 1
    keep = {candidates[j] for j in perm[:n]}
    return ParameterSelection(free=[k for k in candidates if k in keep],
                              held=[k for k in candidates if k not in keep], pivots=pivots)


def _check_receptances(measurements: Sequence[MeasuredPointFrf]) -> None:
    for i, m in enumerate(measurements):
        if not np.all(np.abs(m.receptance) > 0) or not np.all(np.isfinite(m.receptance)):
            raise InvalidInputError(f"measurements[{i}].receptance", "zero or non-finite values", "finite, non-zero values")


def joint_residuals(model: MultibodyModel, measurements: Sequence[MeasuredPointFrf], free: Sequence[str],
                    x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of :func:`identify_joints` at log-parameters ``x`` and their Jacobian.

    Returns
    -------
    r : ndarray
        Real parts of log(H_model / H_measured) of every measurement and line, then the wrapped
        imaginary parts (phase errors) [-].
    J : ndarray, shape (r.size, len(free))
        ∂r / ∂x, analytical (see :func:`identify_joints`).
    """
    joints = {j.name: j for j in model.joints}
    where = [(joints[k.rsplit(".", 1)[0]], k.rsplit(".", 1)[1]) for k in free]
    # measurements at one point, position and frequency grid share one solve
    groups: dict[tuple, list[int]] = {}
    for i, m in enumerate(measurements):
        groups.setdefault((m.body, tuple(m.point), tuple(sorted(m.positions.items())), m.freq.tobytes()), []).append(i)
    values = np.exp(x)
    mdl = model.with_parameters(dict(zip(free, values)))
    logs = [None] * len(measurements)
    grads = [None] * len(measurements)
    for idx in groups.values():
        m0 = measurements[idx[0]]
        mats = mdl.assemble(m0.positions)
        T = mdl.point_map(m0.body, m0.point, m0.positions)
        w = 2 * np.pi * np.asarray(m0.freq, float)
        D = mats.K - w[:, None, None] ** 2 * mats.M + 1j * w[:, None, None] * mats.C
        X = np.linalg.solve(D, np.broadcast_to(T.T.astype(complex), (w.size, *T.T.shape)))  # D⁻¹ Tᵀ
        H = T @ X
        U = np.empty((len(free), w.size, 3), dtype=complex)  # bᵀ D⁻¹ Tᵀ of each parameter
        for q, (jt, par) in enumerate(where):
            p = np.asarray(jt.point, float) + _shift(jt.moves_with, m0.positions)
            B = mdl._joint_map(jt.child, p, m0.positions)
            if jt.parent is not None:
                B = B - mdl._joint_map(jt.parent, p, m0.positions)
            U[q] = np.einsum("n,fnr->fr", B[int(par[1:])], X)
            if par[0] == "c":
                U[q] *= np.sqrt(1j * w)[:, None]
        for i in idx:
            m = measurements[i]
            r, e = _AX[m.response], _AX[m.excitation]
            h = H[:, r, e]
            logs[i] = np.log(h / m.receptance)
            # d log h / d log p = p (∂h/∂p) / h
            grads[i] = -(U[:, :, r] * U[:, :, e]) * values[:, None] / h
    res = np.concatenate(logs)
    G = np.concatenate(grads, axis=1).T
    # log-magnitude and phase (wrapped) errors: far smoother in the parameters than the
    # complex difference, whose lightly damped peaks make the cost surface rugged
    return np.concatenate([res.real, np.angle(np.exp(1j * res.imag))]), np.vstack([G.real, G.imag])


#: weight of the prior residual on log(p / p_nominal) [-], against residuals of order the noise
#: (0.01-0.1) on hundreds of lines
PRIOR_WEIGHT = 1e-3

#: default evaluation limit of :func:`identify_joints` [-]: the fits of identifiable parameters
#: end in 5-20 evaluations; one evaluation of 84 parameters on 600 lines takes about 0.06 s, so
#: the limit stops a fit that does not end after about 12 s there
MAX_EVALUATIONS = 200

#: :func:`identifiable_parameters` keeps a parameter while its pivot is at least this fraction of
#: the largest [-]
MIN_PIVOT_FRACTION = 1e-2

#: and at most this many (two joints' stiffnesses and dampings) [-]
MAX_IDENTIFIABLE = 24

#: pivots closer than this fraction of each other are kept or left out together [-]
PAIR_TOLERANCE = 1e-3


def _log_sd(jac: np.ndarray, fun: np.ndarray) -> list[float]:
    """Standard deviations of the parameters from the Jacobian of the residuals at the solution
    (linearised least squares: cov = s² (JᵀJ)⁻¹, s² = |r|² / (m - p)); inf for a parameter that
    takes part in a direction the measurements do not determine (an eigenvalue of the
    correlation matrix below 1e-12 of its largest)."""
    m, p = jac.shape
    s2 = float(fun @ fun) / max(m - p, 1)
    A = jac.T @ jac
    d = np.sqrt(np.diag(A))
    out = np.full(p, np.inf)
    ok = d > 0
    if not ok.any():
        return out.tolist()
    # scale to unit diagonal so that the test sees the correlations, not the units
    R = A[np.ix_(ok, ok)] / np.outer(d[ok], d[ok])
    ev, V = np.linalg.eigh(R)
    good = ev > 1e-12 * ev[-1]
    cov = (V[:, good] / ev[good]) @ V[:, good].T
    loose = np.any(np.abs(V[:, ~good]) > 1e-3, axis=1) if (~good).any() else np.zeros(R.shape[0], bool)
    sd = np.sqrt(s2 * np.maximum(np.diag(cov), 0.0)) / d[ok]
    sd[loose] = np.inf
    out[ok] = sd
    return out.tolist()


#: the tool tip of :func:`seed_machine` (body, point at home position [m])
TOOL_TIP = ("cutter", (0.0, -0.3, 0.17))


def seed_machine() -> MultibodyModel:
    """A machine with the structure of the seed paper's Fig. 7 (vertical spindle along z).

    Cutter, tool holder, two spindle segments, headstock and x-slide ride on a frame that moves in
    y on the fixed base. Masses, inertias and joint values are plausible round numbers for a
    500-mm-class machining centre, not data of the paper's machine (which it does not publish),
    chosen so that the tool-point FRF is dominated, as the paper's measured one is, by the cutter
    bending in its shrink-fit holder: a mode near 2834 Hz (seed paper sec. 3.6) with a stiffness
    of order 1e7 N/m and a few per cent damping, in x and y alike. The spindle and guide joints are
    one to two orders stiffer at the tool point (bearing sets and preloaded guides), so their modes
    (120-450 Hz) are each several times less compliant there.
    """
    def cyl(m, r, h):
        ixy = m * (3 * r**2 + h**2) / 12
        return (ixy, ixy, m * r**2 / 2)

    def box(m, a, b, c):
        return (m * (b**2 + c**2) / 12, m * (a**2 + c**2) / 12, m * (a**2 + b**2) / 12)

    xy = ("x", "y")
    bodies = (
        Body("frame", 900.0, box(900.0, 1.2, 0.8, 1.6), (0.0, 0.0, 0.8), ("y",)),
        Body("x_slide", 250.0, box(250.0, 0.5, 0.5, 0.4), (0.0, -0.1, 1.2), xy),
        Body("headstock", 150.0, box(150.0, 0.3, 0.3, 0.7), (0.0, -0.3, 0.8), xy),
        Body("spindle_upper", 8.0, cyl(8.0, 0.04, 0.25), (0.0, -0.3, 0.55), xy),
        Body("spindle_lower", 6.0, cyl(6.0, 0.04, 0.15), (0.0, -0.3, 0.36), xy),
        Body("holder", 1.5, cyl(1.5, 0.025, 0.08), (0.0, -0.3, 0.25), xy),
        Body("cutter", 0.05, cyl(0.05, 0.004, 0.06), (0.0, -0.3, 0.19), xy),
    )
    k_guide, r_guide = 4e8, 4e7
    joints = (
        Joint("y_guides", None, "frame", (0.0, 0.0, 0.2), (k_guide,) * 3 + (r_guide,) * 3, (4e4,) * 3 + (4e3,) * 3, ("y",)),
        # carriages of the x-slide ride on the frame rails: the point moves with x, the frame does not
        Joint("x_guides", "frame", "x_slide", (0.0, -0.1, 1.0), (3e8,) * 3 + (6e7,) * 3, (3e4,) * 3 + (6e3,) * 3, xy),
        Joint("headstock_mount", "x_slide", "headstock", (0.0, -0.25, 1.1), (5e8,) * 3 + (8e7,) * 3, (5e4,) * 3 + (8e3,) * 3, xy),
        # front and rear bearing sets 0.25 m apart: the tilting stiffness k s^2 / 2 of two 2e8 N/m sets
        Joint("rear_bearing", "headstock", "spindle_upper", (0.0, -0.3, 0.65), (4e8,) * 3 + (8e6,) * 3, (4e3,) * 3 + (400.0,) * 3, xy),
        Joint("spindle_coupling", "spindle_upper", "spindle_lower", (0.0, -0.3, 0.43), (8e8,) * 3 + (6e6,) * 3, (8e3,) * 3 + (150.0,) * 3, xy),
        Joint("hsk_interface", "spindle_lower", "holder", (0.0, -0.3, 0.29), (1e9,) * 3 + (2e7,) * 3, (3e3,) * 3 + (150.0,) * 3, xy),
        # the cutter's bending in the holder: k_tip ~ k_rot / (0.045 m lever)^2 ~ 7e6 N/m at ~2.8 kHz
        Joint("shrink_fit", "holder", "cutter", (0.0, -0.3, 0.215), (2e9,) * 3 + (1.5e4,) * 3, (1e3,) * 3 + (0.02,) * 3, xy),
    )
    return MultibodyModel(bodies, joints)
