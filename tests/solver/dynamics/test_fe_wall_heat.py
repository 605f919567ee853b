"""Heat conduction and thermal expansion of in-process wall states (solver.dynamics.fe_thermal):
against the steady 1-D rod and the thermal bending of a slender column."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from solver.dynamics import fe_thermal as th
from solver.dynamics import fe_workpiece as fe

ALU = fe.Material(youngs_modulus=71.7e9, poisson_ratio=0.33, density=2810.0, rayleigh_alpha=90.0,
                  rayleigh_beta=1.5e-6, conductivity=130.0, specific_heat=960.0)


def _state(wall):
    return fe.solve_state(wall, ALU, (), mesh=fe.wall_mesh(wall), modes_kept=1)


def test_steady_heat_over_a_side_face_is_the_rod_with_a_distributed_source():
    # heat Q over the whole +y face of a 10 x 200 x 10 mm column clamped (Theta = 0) at its foot:
    # along z a rod with a uniform source, kappa A Theta'' = -Q / H, so the face's mean over the
    # height is Q H / (3 kappa A); across the thickness the face is hotter than the section's
    # mean by q t / (3 kappa) (q = Q / (L H)). Backward Euler run long past the slowest time
    # constant (4 H^2 / (pi^2 a) = 95 s) reaches it.
    L, H, t, Q = 0.01, 0.2, 0.01, 10.0
    wall = fe.Wall(length=L, height=H, thickness=t, element_size=0.005)
    solved = _state(wall)
    heat = th.state_heat(solved, wall, ALU)
    w = fe.contact_weights(solved, fe.Contact(1, 1, (0.0, 0.0, 0.0), 1.0, (-H, 0.0)))
    theta = th.advance_temperature(heat, np.zeros(heat.free.size), w, Q, 5000.0, steps=20)
    face = float(w[heat.free] @ theta)
    k = ALU.conductivity
    want = Q * H / (3 * k * L * t) + (Q / (L * H)) * t / (3 * k)
    assert face == pytest.approx(want, rel=1e-3)  # -0.005 % measured


def test_thermal_bending_of_a_column_is_beam_theory():
    # Theta linear across the thickness, dT from the -y to the +y face, zero on the clamped foot
    # (eq. 7): curvature alpha dT / t where the gradient is full; the tip of the centre line
    # deflects by -integral of kappa(z) (H - z) dz towards -y (the hot face lengthens). The foot's
    # element carries the field from 0 to full quadratically, as the mesh interpolates it.
    L, H, t, dT, alpha, h = 0.01, 0.2, 0.01, 10.0, 23e-6, 0.005
    wall = fe.Wall(length=L, height=H, thickness=t, element_size=h)
    solved = _state(wall)
    heat = th.state_heat(solved, wall, ALU, expansion_coefficient=alpha)
    loc = solved.basis.doflocs[:, heat.free]
    theta = dT * loc[1] / t
    top = np.flatnonzero(np.all(np.isclose(solved.basis.doflocs, np.array([[0.0], [0.0], [0.0]]), atol=1e-12), axis=0))
    w = np.zeros(solved.basis.N)
    w[top] = 1.0
    u = th.expansion_displacement(heat, theta, w)

    def ramp(s):  # the temperature's share along the height from the foot
        r = min(s / h, 1.0)
        return 3 * r - 2 * r * r if r < 1 else 1.0

    kappa = alpha * dT / t
    want = -quad(lambda s: kappa * ramp(s) * (H - s), 0.0, H, points=[h])[0]
    assert u[1] == pytest.approx(want, rel=0.01)  # +0.4 % measured
    assert abs(u[0]) < 1e-3 * abs(want)


def test_temperature_carried_to_a_state_without_material_keeps_the_rest():
    wall = fe.Wall(length=0.04, height=0.02, thickness=0.004, element_size=0.005)
    removed = (fe.Box((0.0, 0.001, -0.01), (0.02, 0.002, 0.0)),)
    mesh = fe.wall_mesh(wall, removed)
    a = th.state_heat(fe.solve_state(wall, ALU, (), mesh=mesh, modes_kept=1), wall, ALU)
    b = th.state_heat(fe.solve_state(wall, ALU, removed, mesh=mesh, modes_kept=1), wall, ALU)
    theta = 1.0 + a.node_keys[:, 2] * 1e-9  # any field: here linear in z
    moved = th.carry_temperature(a, b, theta)
    assert b.free.size < a.free.size
    assert np.allclose(moved, 1.0 + b.node_keys[:, 2] * 1e-9)


def _stretches(contacts, front=0.0):
    from solver.simulate.path import PathStretch

    return [PathStretch(start_revolution=k, end_revolution=k + 1, position_mm=(0.0, 0.0, 0.0), front_mm=front,
                        removed=(), wall_thickness_mm=0.0, basis=None, contact=c) for k, c in enumerate(contacts)]


def test_the_path_heat_reaches_the_rod_limit():
    # PathHeat fed a constant cutting power over the whole face of the column: its edge
    # temperature tends to the preheat plus the rod's steady rise (first test)
    from solver.simulate.path import FieldHeat, PathHeat

    L, H, t, Q, eta = 0.01, 0.2, 0.01, 10.0, 0.25
    wall = fe.Wall(length=L, height=H, thickness=t, element_size=0.005)
    contact = fe.Contact(1, 1, (0.0, 0.0, 0.0), 1.0, (-H, 0.0))
    n = 25
    stretches = _stretches([contact] * (n + 1))
    heat = PathHeat(stretches, {0.0: _state(wall)}, wall, ALU, 20.0, FieldHeat(heat_fraction=eta), 0.0)
    for k in range(n):
        heat.state(k)
        heat.advance(k, Q / eta * 200.0, 200.0)
    edge, offset = heat.state(n)
    k_ = ALU.conductivity
    want = 20.0 + Q * H / (3 * k_ * L * t) + (Q / (L * H)) * t / (3 * k_)
    assert edge == pytest.approx(want, rel=1e-3)  # -2e-5 measured
    assert heat.edge[0] == 20.0 and np.all(offset == 0.0)


def test_a_moving_heat_input_keeps_the_heat_it_was_given():
    # over half a second the heat diffuses about sqrt(a t) = 5 mm, far from the clamped foot 17 mm
    # below the engaged band: all the heat entered along the moving contact is still in the wall,
    # and the edge under the moving contact stays cooler than under a standing one
    from solver.simulate.path import FieldHeat, PathHeat

    wall = fe.Wall(length=0.08, height=0.025, thickness=0.003)
    xs = np.linspace(-0.03, 0.03, 10)
    moving = [fe.Contact(1, 1, (x, 0.0, 0.0), 0.005, (-0.008, 0.0)) for x in xs]
    standing = [moving[0]] * 10
    solved = {0.0: _state(wall)}
    out = {}
    for name, contacts in (("moving", moving), ("standing", standing)):
        heat = PathHeat(_stretches(contacts + contacts[-1:]), solved, wall, ALU, 25.0, FieldHeat(heat_fraction=0.5), 0.0)
        for k in range(10):
            heat.state(k)
            heat.advance(k, 100.0 * 0.05, 0.05)  # 50 W into the wall for 0.05 s
        out[name] = (heat.state(10)[0], heat.heat_content())
    # (24.98 J measured: the coarse quadratic elements leak a trace towards the clamp)
    assert out["moving"][1] == pytest.approx(25.0, rel=3e-3)
    assert out["standing"][1] == pytest.approx(25.0, rel=3e-3)
    assert out["moving"][0] < out["standing"][0]
