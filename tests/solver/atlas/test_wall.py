"""The wall geometry against plate theory, and the in-process part by element removal against a
fresh solve of the same state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.dynamics import fe_workpiece as fe
from solver.errors import InvalidInputError

ALU = fe.Material(youngs_modulus=71.7e9, poisson_ratio=0.33, density=2810.0, rayleigh_alpha=90.0,
                  rayleigh_beta=1.5e-6)
L, H = 0.120, 0.040


def plate_strip_first_hz(t: float, height: float = H, m: fe.Material = ALU) -> float:
    """First bending frequency of a cantilever plate strip (clamped along one long edge, free
    opposite): a cantilever beam with the plate rigidity D = E t^3 / (12 (1 - nu^2)),
    f = (1.8751^2 / (2 pi H^2)) sqrt(D / (rho t))."""
    D = m.youngs_modulus * t**3 / (12 * (1 - m.poisson_ratio**2))
    return 1.87510407**2 / (2 * math.pi * height**2) * math.sqrt(D / (m.density * t))


def _side_contact(x=0.0, sign=1):
    return fe.Contact(normal_axis=1, normal_sign=sign, center=(x, 0.0, 0.0), radius=0.006, z_range=(-H, 0.0))


@pytest.mark.parametrize("t", [0.003, 0.0015])
def test_first_wall_mode_is_that_of_a_plate_strip(t):
    # 120 x 40 mm wall clamped at its bottom face (no base), default 10 mm quadratic hexahedra:
    # 12 x 4 elements over length x height and one through the thickness. The free ends of a
    # 3:1 plate lower the first mode slightly below the plate strip; the mesh raises it slightly.
    wall = fe.Wall(length=L, height=H, thickness=t)
    s = fe.in_process_modes(wall, ALU, (), _side_contact(), modes_kept=3)
    assert s.elements == 48
    assert s.all_freq[0] == pytest.approx(plate_strip_first_hz(t), rel=0.02)
    # the first mode bends the wall across its thickness: it moves the side face along y
    assert abs(s.modes.direction[0, 1]) > 0.99


# the two full-height passes of atlas.md: 0.75 mm off the +y face, then 0.75 mm off the -y face
PASS_1 = fe.Box((-L / 2, 0.00075, -H), (L / 2, 0.0015, 0.0))
PASS_2 = fe.Box((-L / 2, -0.0015, -H), (L / 2, -0.00075, 0.0))
STATION_PLANES = tuple(fe.Box((x, -0.0015, -H), (x, 0.0015, 0.0)) for x in np.linspace(-L / 2, L / 2, 9))


@pytest.mark.parametrize("removed, left", [((), 0.003), ((PASS_1,), 0.00225), ((PASS_1, PASS_2), 0.0015)])
def test_element_removal_matches_a_fresh_solve_of_the_same_state(removed, left):
    # element removal on the mesh that conforms to both passes and the 9 stations of each
    # (16 x 3 x 4 elements) against the remaining wall meshed on its own (12 x 1 x 4)
    path_mesh = fe.wall_mesh(fe.Wall(L, H, 0.003), (PASS_1, PASS_2, *STATION_PLANES))
    removal = fe.in_process_modes(fe.Wall(L, H, 0.003), ALU, removed, _side_contact(), mesh=path_mesh, modes_kept=3)
    fresh = fe.in_process_modes(fe.Wall(L, H, left), ALU, (), _side_contact(), modes_kept=3)
    assert removal.elements == 192 - 64 * len(removed)
    assert fresh.elements == 48
    np.testing.assert_allclose(removal.all_freq[:3], fresh.all_freq[:3], rtol=0.01)
    assert removal.removed_volume == pytest.approx(sum(b.volume for b in removed), rel=1e-12)


def test_a_half_cut_pass_lowers_the_wall_between_the_uncut_and_the_cut_state():
    path_mesh = fe.wall_mesh(fe.Wall(L, H, 0.003), (PASS_1, *STATION_PLANES))
    half = fe.Box((-L / 2, 0.00075, -H), (0.0, 0.0015, 0.0))
    f = [fe.in_process_modes(fe.Wall(L, H, 0.003), ALU, r, _side_contact(), mesh=path_mesh, modes_kept=1).all_freq[0]
         for r in ((), (half,), (PASS_1,))]
    assert f[0] > f[1] > f[2]


def test_wall_validation_names_the_field():
    with pytest.raises(InvalidInputError, match="workpiece.geometry.base_length"):
        fe.wall_mesh(fe.Wall(L, H, 0.003, base_length=0.1, base_width=0.04, base_thickness=0.01))
    with pytest.raises(InvalidInputError, match="workpiece.geometry.thickness"):
        fe.wall_mesh(fe.Wall(L, H, 0.0))


def test_spectrum_slicing_finds_every_mode_of_a_dense_solve(monkeypatch):
    # 20 modes per slice (instead of 120) on a small wall mesh: 150 modes from 8 slices against
    # the dense generalized eigensolver on the same matrices
    import scipy.linalg as sla

    wall = fe.Wall(length=L, height=H, thickness=0.003, element_size=0.015)
    mesh = fe.wall_mesh(wall)
    _, _, K, M = fe._state_matrices(wall, ALU, mesh)
    assert K.shape[0] > 600
    monkeypatch.setattr(fe, "SLICE_MODES", 20)
    omega, V = fe.lowest_modes(K, M, 150)
    w2 = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True, subset_by_index=[0, 149])
    np.testing.assert_allclose(omega, np.sqrt(w2), rtol=1e-8)
    np.testing.assert_allclose(V.T @ (M @ V), np.eye(150), atol=1e-8)
