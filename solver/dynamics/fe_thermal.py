"""Finite-element heat conduction in a clamped workpiece, heated by the cut.

The seed paper's heat equation (section 3.3, eq. 5) without the thermo-elastic coupling term,
rho c_v Theta_t = kappa Laplace(Theta) + s, with Theta = 0 on the clamped face Gamma_T (eq. 7: the
large machine table holds the reference temperature) and the other faces insulated (convection
to air moves a negligible share of the heat over a cut of seconds). The heat of the cut enters
uniformly over the same cut region that carries the cutting force in
:mod:`~solver.dynamics.fe_workpiece`, and the edge temperature is the mean over it.

Semi-discretely C Theta' + K Theta = w Q(t) and T_edge = T0 + w^T Theta, with w the region
weights. Two reductions feed the simulation's lumped balance C_eff T' = eta P - G (T - T0):
G = 1 / R with the steady resistance R = w^T K^-1 w, and C_eff = tau / R with tau either the mean
time of the step response, w^T K^-1 C K^-1 w / R (exact, no eigenvectors), or the time constant
that reproduces the finite-element step response at the end of the simulated cut.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import InvalidInputError
from .fe_workpiece import (
    Material,
    TBar,
    assemble,
    clamped_nodes,
    cut_region,
    mesh_and_basis,
    validate_material,
)


@dataclass(frozen=True, eq=False)
class ThermalFeModel:
    """Assembled heat conduction of a clamped workpiece (free dofs only).

    Parameters
    ----------
    geometry : TBar
    material : Material
    free : ndarray of int
        Scalar dofs off the clamped face.
    K : scipy.sparse.csc_matrix
        Conductance matrix [W/K].
    C : scipy.sparse.csc_matrix
        Heat capacity matrix [J/K].
    """

    geometry: TBar
    material: Material
    free: np.ndarray
    K: sp.csc_matrix
    C: sp.csc_matrix


@dataclass(frozen=True)
class ThermalResponse:
    """Edge temperature response of the workpiece to heat entering at the cut region.

    Parameters
    ----------
    resistance : float
        Steady rise of the edge temperature per watt [K/W].
    mean_time : float
        Mean time of the step response, integral of (1 - s(t)/s_inf) dt [s].
    slowest_time_constant : float
        Time constant of the slowest conduction mode [s].
    """

    resistance: float
    mean_time: float
    slowest_time_constant: float


@dataclass(frozen=True)
class EdgeTemperature:
    """Edge temperature over time.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Times [s].
    temperature : ndarray, shape (n,)
        Mean temperature of the cut region [degC].
    """

    time: np.ndarray
    temperature: np.ndarray


@functools.lru_cache(maxsize=16)
def thermal_model(geometry: TBar, material: Material) -> ThermalFeModel:
    """Assemble the heat conduction of the clamped workpiece (cached by geometry and material).

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material; conductivity, density and specific heat are used [SI].

    Returns
    -------
    ThermalFeModel
    """
    from skfem import BilinearForm
    from skfem.helpers import dot, grad

    validate_material(material)
    mesh, sb = mesh_and_basis(geometry)
    kappa = material.conductivity
    rho_c = material.density * material.specific_heat

    @BilinearForm
    def conduction(u, v, w):
        return kappa * dot(grad(u), grad(v))

    @BilinearForm
    def capacity(u, v, w):
        return rho_c * u * v

    K, C = assemble(mesh, sb, (conduction, capacity), vector=False, key=("heat", kappa, rho_c))
    free = np.setdiff1d(np.arange(sb.N), clamped_nodes(geometry, sb))
    return ThermalFeModel(geometry, material, free, K[free][:, free].tocsc(), C[free][:, free].tocsc())


@functools.lru_cache(maxsize=64)
def _response(geometry: TBar, material: Material, cut_point: tuple, cut_radius: float) -> ThermalResponse:
    m = thermal_model(geometry, material)
    w = cut_region(geometry, cut_point, cut_radius).weights[m.free]
    u = spla.splu(m.K).solve(w)
    R = float(w @ u)
    tau = float(u @ (m.C @ u)) / R
    lam = spla.eigsh(m.K, k=1, M=m.C, sigma=0.0, which="LM", return_eigenvectors=False)
    return ThermalResponse(resistance=R, mean_time=tau, slowest_time_constant=float(1.0 / lam.min()))


def thermal_response(
    geometry: TBar, material: Material, cut_point=(0.0, 0.0, 0.0), cut_radius: float = 0.004
) -> ThermalResponse:
    """Steady resistance and time scales of the edge temperature.

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI].
    cut_point : array_like, shape (3,)
        Cut point, workpiece frame [m].
    cut_radius : float
        Radius of the heated region [m].

    Returns
    -------
    ThermalResponse
    """
    P = tuple(float(v) for v in np.asarray(cut_point, dtype=float).reshape(-1))
    cut_region(geometry, P, cut_radius)  # validates the point and the radius
    return _response(geometry, material, P, float(cut_radius))


def edge_temperature(
    geometry: TBar,
    material: Material,
    time,
    heat_rate,
    cut_point=(0.0, 0.0, 0.0),
    cut_radius: float = 0.004,
    preheat: float = 25.0,
) -> EdgeTemperature:
    """Edge temperature under a heat input history, by backward-Euler finite elements.

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI].
    time : array_like, shape (n,)
        Increasing times, starting where the workpiece is at ``preheat`` [s].
    heat_rate : array_like, shape (n,) or float
        Heat flowing into the workpiece, held over each step at its value at the step's end [W].
    cut_point : array_like, shape (3,)
        Cut point, workpiece frame [m].
    cut_radius : float
        Radius of the heated region [m].
    preheat : float
        Initial and clamp temperature T0 [degC].

    Returns
    -------
    EdgeTemperature
    """
    t = np.ascontiguousarray(np.atleast_1d(np.asarray(time, dtype=float)))
    q = np.broadcast_to(np.asarray(heat_rate, dtype=float), t.shape).copy()
    if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InvalidInputError("time", t.tolist()[:5], "at least two finite, increasing times")
    if not np.all(np.isfinite(q)):
        raise InvalidInputError("heat_rate", q.tolist()[:5], "finite heat rates [W]")
    if not math.isfinite(preheat):
        raise InvalidInputError("preheat", preheat, "a finite temperature [degC]")
    m = thermal_model(geometry, material)
    w = cut_region(geometry, cut_point, cut_radius).weights[m.free]
    theta = np.zeros(w.size)
    out = np.empty(t.size)
    out[0] = 0.0
    lu, lu_dt = None, None
    for i in range(1, t.size):
        dt = t[i] - t[i - 1]
        if lu is None or not math.isclose(dt, lu_dt, rel_tol=1e-9):
            # uniform steps (the usual case) factorise once
            lu, lu_dt = spla.splu((m.C / dt + m.K).tocsc()), dt
        theta = lu.solve(m.C @ theta / dt + w * q[i])
        out[i] = w @ theta
    return EdgeTemperature(time=t, temperature=preheat + out)


def lumped_thermal_model(
    geometry: TBar,
    material: Material,
    heat_fraction: float,
    cut_point=(0.0, 0.0, 0.0),
    cut_radius: float = 0.004,
    duration: float | None = None,
):
    """The simulation's lumped heat balance fitted to the finite-element edge temperature.

    Parameters
    ----------
    geometry : TBar
        Geometry [m].
    material : Material
        Material [SI].
    heat_fraction : float
        Fraction of the cutting power entering the workpiece [-].
    cut_point : array_like, shape (3,)
        Cut point, workpiece frame [m].
    cut_radius : float
        Radius of the heated region [m].
    duration : float, optional
        Length of the cut [s]. Given: the time constant reproduces the finite-element step
        response at this time (right over the simulated cut); None: the mean time of the step
        response (right over long times).

    Returns
    -------
    solver.simulate.ThermalModel
        Conductance 1/R and heat capacity tau/R.
    """
    from ..simulate import ThermalModel

    if not (math.isfinite(heat_fraction) and 0 <= heat_fraction <= 1):
        raise InvalidInputError("thermal.heat_fraction", heat_fraction, "in [0, 1]")
    r = thermal_response(geometry, material, cut_point, cut_radius)
    tau = r.mean_time
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise InvalidInputError("duration", duration, "> 0 s")
        times = np.linspace(0.0, duration, 201)
        rise = edge_temperature(geometry, material, times, 1.0, cut_point, cut_radius, 0.0).temperature[-1]
        frac = min(rise / r.resistance, 1.0 - 1e-12)
        tau = duration / -math.log1p(-frac)
    return ThermalModel(heat_fraction=float(heat_fraction), heat_capacity=tau / r.resistance,
                        conductance=1.0 / r.resistance)


# ------------------------------------------------------------------ in-process states (the wall)
@dataclass(frozen=True, eq=False)
class StateHeat:
    """Heat conduction and thermal expansion of one in-process state of a wall.

    Parameters
    ----------
    solved : SolvedState
        The state (mesh, basis, elastic matrices) of :func:`~solver.dynamics.fe_workpiece.solve_state`.
    free : ndarray of int
        Scalar nodes off the clamped face (Theta = 0 there, eq. 7).
    K, C : scipy.sparse.csc_matrix
        Conductance [W/K] and heat capacity [J/K] matrices on them.
    node_keys : ndarray of int64, shape (n_free, 3)
        Their locations in nanometres (the same in every state of one mesh).
    expansion : scipy.sparse.csr_matrix or None
        Load of the thermal stress 3 K alpha Theta I of eq. (3) per unit temperature rise: rows the
        free displacement dofs, columns the free nodes [N/K]; None without an expansion
        coefficient.
    """

    solved: object
    free: np.ndarray
    K: sp.csc_matrix
    C: sp.csc_matrix
    node_keys: np.ndarray
    expansion: sp.csr_matrix | None
    factors: dict = field(default_factory=dict, repr=False)  # sparse LU factors by use, reused

    def factor(self, key, matrix) -> spla.SuperLU:
        """The LU factors of ``matrix`` under ``key`` (computed once per state)."""
        if key not in self.factors:
            self.factors[key] = spla.splu(sp.csc_matrix(matrix))
        return self.factors[key]


def _coupling_matrix(mesh, coef: float) -> sp.csr_matrix:
    """Global coef * integral Theta div(v) (rows vector dof 3 k + c, columns scalar node k) of
    quadratic hexahedra: Theta and v quadratic, so 3 Gauss points per direction are exact on
    straight-edged elements."""
    from skfem import Basis, ElementHex2

    b = Basis(mesh, ElementHex2(), intorder=4)
    val = np.stack([np.asarray(phi[0]) for phi in b.basis])  # (27, nel, nq)
    grad = np.stack([phi[0].grad for phi in b.basis])  # (27, 3, nel, nq)
    Ae = coef * np.einsum("icen,jen,en->eicj", grad, val, b.dx)  # (nel, 27, 3, 27)
    sd = b.element_dofs  # (27, nel)
    rows = np.broadcast_to((3 * sd.T[:, :, None] + np.arange(3))[:, :, :, None], Ae.shape).ravel()
    cols = np.broadcast_to(sd.T[:, None, None, :], Ae.shape).ravel()
    return sp.coo_matrix((Ae.ravel(), (rows, cols)), shape=(3 * b.N, b.N)).tocsr()


def state_heat(solved, geometry, material: Material, expansion_coefficient: float | None = None) -> StateHeat:
    """Heat conduction (eqs. 5, 7 without the thermo-elastic term) and, given an expansion
    coefficient alpha [1/K], the thermal-stress load of eq. (3) on a solved wall state."""
    from skfem.helpers import dot, grad
    from skfem import BilinearForm

    from .fe_workpiece import location_keys

    validate_material(material)
    kappa = material.conductivity
    rho_c = material.density * material.specific_heat

    @BilinearForm
    def conduction(u, v, w):
        return kappa * dot(grad(u), grad(v))

    @BilinearForm
    def capacity(u, v, w):
        return rho_c * u * v

    sb = solved.basis
    K, C = assemble(solved.mesh, sb, (conduction, capacity), vector=False, key=("heat", kappa, rho_c))
    tol = 1e-9 * max(geometry.height, geometry.length)
    free = np.flatnonzero(np.abs(sb.doflocs[2] - geometry.clamp_z) >= tol)
    coupling = None
    if expansion_coefficient is not None:
        E, nu = material.youngs_modulus, material.poisson_ratio
        bulk3 = E / (1 - 2 * nu)  # 3 K = 3 lambda + 2 mu
        coupling = _coupling_matrix(solved.mesh, bulk3 * float(expansion_coefficient))[solved.free][:, free]
    return StateHeat(solved=solved, free=free, K=K[free][:, free].tocsc(), C=C[free][:, free].tocsc(),
                     node_keys=location_keys(sb.doflocs)[free], expansion=coupling)


def carry_temperature(old: StateHeat, new: StateHeat, theta: np.ndarray) -> np.ndarray:
    """A temperature field of one state on the next one's free nodes (same locations; the heat
    of the removed material leaves with the chips)."""
    index = {tuple(k): i for i, k in enumerate(old.node_keys.tolist())}
    src = np.array([index.get(tuple(k), -1) for k in new.node_keys.tolist()], dtype=np.int64)
    out = np.zeros(new.free.size)
    out[src >= 0] = theta[src[src >= 0]]
    return out


def advance_temperature(heat: StateHeat, theta: np.ndarray, weights: np.ndarray, heat_rate: float,
                        duration: float, steps: int = 4) -> np.ndarray:
    """Advance C Theta' + K Theta = w Q over ``duration`` [s] with ``heat_rate`` Q [W] entering
    with the nodal ``weights`` (backward Euler, ``steps`` steps)."""
    dt = duration / steps
    lu = heat.factor(("euler", round(dt, 15)), heat.C / dt + heat.K)
    q = weights[heat.free] * heat_rate
    for _ in range(steps):
        theta = lu.solve(heat.C @ theta / dt + q)
    return theta


def expansion_displacement(heat: StateHeat, theta: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Mean quasi-static thermal displacement of the contact (workpiece frame) [m]: K u = B Theta."""
    solved = heat.solved
    u = heat.factor("stiffness", solved.stiffness).solve(heat.expansion @ theta)
    full = np.zeros(3 * solved.basis.N)
    full[solved.free] = u
    return np.array([weights @ full[c::3] for c in range(3)])
