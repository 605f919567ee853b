"""Mean forces of a rigid cut against the closed-form average forces (Altintas, Manufacturing
Automation, 2nd ed., eqs. 2.60-2.62), integrated here with the sign convention of the kernel
(forces on the tool Fx = -Ft cos phi - Fr sin phi, Fy = Ft sin phi - Fr cos phi, Fz = -Fa; the
workpiece feels the opposite)."""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import Cut, CutLaw, MillingSystem, ModalSet, Tool
from solver.simulate import simulate_cut

from _simulate_kit import rpm


def closed_form_mean_force_on_workpiece(N, a, f, law, st, ex):
    """Altintas' average forces over a revolution, for the tool, negated."""
    def fx(p):
        return N * a * f / (8 * np.pi) * (law.K_t * np.cos(2 * p) - law.K_r * (2 * p - np.sin(2 * p))) + \
            N * a / (2 * np.pi) * (-law.K_te * np.sin(p) + law.K_re * np.cos(p))

    def fy(p):
        return N * a * f / (8 * np.pi) * (law.K_t * (2 * p - np.sin(2 * p)) + law.K_r * np.cos(2 * p)) - \
            N * a / (2 * np.pi) * (law.K_te * np.cos(p) + law.K_re * np.sin(p))

    def fz(p):
        return N * a / (2 * np.pi) * (law.K_a * f * np.cos(p) - law.K_ae * p)

    return -np.array([fx(ex) - fx(st), fy(ex) - fy(st), fz(ex) - fz(st)])


@pytest.mark.parametrize(
    "flutes, helix_deg, radial_ratio, down",
    [(1, 0.0, 1.0, True), (3, 30.0, 0.5, True), (4, 45.0, 0.3, False), (2, 0.0, 0.05, True)],
)
def test_rigid_mean_forces_match_closed_form(flutes, helix_deg, radial_ratio, down):
    D, a, f = 0.012, 2e-3, 1e-4
    law = CutLaw(K_t=7e8, K_r=2.1e8, K_a=1.1e8, K_te=2.4e4, K_re=4.3e4, K_ae=1.0e4)
    cut = Cut(radial_depth=radial_ratio * D, feed_per_tooth=f, down_milling=down)
    system = MillingSystem(
        tool=Tool(diameter=D, flutes=flutes, helix=np.radians(helix_deg), pitch=np.full(flutes, 2 * np.pi / flutes)),
        law=law, machine=ModalSet.concatenate(), workpiece=None, cut=cut)
    r = simulate_cut(system, rpm(9000), a, revolutions=40, sample_rate=40000.0, surface="angular",
                     ramp_revolutions=0)
    st, ex = cut.immersion_angles(D)
    ref = closed_form_mean_force_on_workpiece(flutes, a, f, law, st, ex)
    # 1 %: the acceptance criterion; the residual is the angular quantisation of the immersion
    # window (0.5 deg bins, a fraction of a percent of the immersion) and the sampling of a
    # non-integer number of periods
    scale = np.abs(ref).max()
    np.testing.assert_allclose(r.mean_force, ref, rtol=0.01, atol=0.01 * scale)
    assert r.stable
    # a rigid cut has no vibration at all
    assert np.all(r.tool_displacement == 0.0)
