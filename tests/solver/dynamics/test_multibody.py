"""Multi-body machine model: analytic limit, exact modal export under proportional damping and a
faithful one without it, position dependence, recovery of known joint parameters from the model's
own FRFs, and the seed machine's tool-point dynamics feeding the lobe methods."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from solver.dynamics.multibody import (
    TOOL_TIP,
    Body,
    Joint,
    MeasuredPointFrf,
    MultibodyModel,
    identify_joints,
    seed_machine,
)
from solver.errors import InvalidInputError
from solver.model import Cut, CutLaw, Frf, MillingSystem, ModalSet, Tool
from solver.stability import compute_lobes

F = np.linspace(50.0, 5000.0, 240)


def test_single_body_on_a_joint_is_a_one_dof_oscillator():
    m, k, c = 2.0, 4e6, 80.0
    body = Body("b", m, (1e-3, 1e-3, 1e-3), (0.0, 0.0, 0.0))
    joint = Joint("j", None, "b", (0.0, 0.0, 0.0), (k, 2 * k, 3 * k, 1e3, 1e3, 1e3), (c, c, c, 0.1, 0.1, 0.1))
    h = MultibodyModel((body,), (joint,)).frf("b", (0.0, 0.0, 0.0), F)[:, 0, 0]
    w = 2 * np.pi * F
    np.testing.assert_allclose(h, 1.0 / (k - m * w**2 + 1j * w * c), rtol=1e-10)


def test_matrices_symmetric_and_positive_definite():
    mats = seed_machine().assemble({"x": 0.2, "y": -0.1})
    for A in (mats.M, mats.C, mats.K):
        np.testing.assert_allclose(A, A.T, atol=1e-9 * np.abs(A).max())
    assert np.linalg.eigvalsh(mats.K).min() > 0 and np.linalg.eigvalsh(mats.M).min() > 0


def test_modal_export_is_exact_with_proportional_damping():
    base = seed_machine()
    # C = beta K makes the undamped modes diagonalise C too: the exported modes reproduce the FRF;
    # beta keeps the stiffest mode (cutter on the shrink fit, ~32 kHz) underdamped (zeta ~ 0.1),
    # as the spec form needs zeta < 1
    joints = tuple(replace(j, damping=tuple(1e-6 * k for k in j.stiffness)) for j in base.joints)
    mdl = MultibodyModel(base.bodies, joints)
    modes = mdl.modes(*TOOL_TIP, f_max=1e9, min_compliance_fraction=0.0)
    direct = mdl.frf(*TOOL_TIP, F)
    np.testing.assert_allclose(modes.receptance(2 * np.pi * F), direct, rtol=1e-6, atol=1e-9 * np.abs(direct).max())


def test_dynamics_depend_on_axis_position():
    mdl = seed_machine()
    a = mdl.modes(*TOOL_TIP, positions={"x": 0.0}, f_max=1000.0)
    b = mdl.modes(*TOOL_TIP, positions={"x": 0.25}, f_max=1000.0)
    # moving the slide changes the lever arm of the x-guide carriages: some mode moves > 1 %
    n = min(a.count, b.count)
    assert np.max(np.abs(a.omega_n[:n] - b.omega_n[:n]) / a.omega_n[:n]) > 0.01
    # ...while moving y carries the whole structure on the base guides, unchanged
    c = mdl.modes(*TOOL_TIP, positions={"y": 0.3}, f_max=1000.0)
    np.testing.assert_allclose(c.omega_n, a.omega_n, rtol=1e-9)


def test_joint_parameters_recovered_from_own_frfs():
    nominal = seed_machine()
    factors = {"hsk_interface.k3": 1.6, "shrink_fit.k4": 0.7, "x_guides.k3": 1.8}
    truth_values = {k: nominal.parameter(k) * f for k, f in factors.items()}
    truth = nominal.with_parameters(truth_values)
    head = ("headstock", (0.0, -0.3, 0.6))
    meas = []
    for x in (0.0, 0.25):
        for body, point in (TOOL_TIP, head):
            h = truth.frf(body, point, F, {"x": x})
            for d in ("x", "y"):
                i = "xyz".index(d)
                meas.append(MeasuredPointFrf(body, point, d, d, F, h[:, i, i], {"x": x}))
    fit = identify_joints(nominal, meas, list(truth_values))
    assert fit.initial_cost > 100 * fit.final_cost
    for key, v in truth_values.items():
        assert fit.values[key] == pytest.approx(v, rel=1e-3), key  # noise-free data: exact up to the solver


def test_invalid_models_rejected():
    b = Body("b", 1.0, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
    with pytest.raises(InvalidInputError, match="one joint per body"):
        MultibodyModel((b,), ())
    with pytest.raises(InvalidInputError, match="stiffnesses > 0"):
        MultibodyModel((b,), (Joint("j", None, "b", (0, 0, 0), (0.0,) * 6, (0.0,) * 6),))
    with pytest.raises(InvalidInputError, match="existing joint"):
        seed_machine().with_parameters({"nope.k0": 1.0})


FINE = np.linspace(20.0, 5000.0, 4000)


def test_seed_machine_is_dominated_by_the_2834_hz_cutter_mode():
    mdl = seed_machine()
    h = mdl.frf(*TOOL_TIP, FINE)
    modes = mdl.modes(*TOOL_TIP, f_max=6000.0)
    peak = 1.0 / (2 * modes.stiffness * modes.zeta)  # receptance peak of each exported mode
    for d in (0, 1):
        mag = np.abs(h[:, d, d])
        f_peak = FINE[np.argmax(mag)]
        # the seed paper's machine mode is 2834 Hz: the tool-point FRF peaks within 1 % of it
        assert abs(f_peak - 2834.0) < 28.0, f_peak
        along = np.abs(modes.direction[:, d]) > 0.99
        j = np.flatnonzero(along)[np.argmax(peak[along])]
        assert abs(modes.omega_n[j] / (2 * np.pi) - 2834.0) < 28.0
        assert 3e6 < modes.stiffness[j] < 3e7 and 0.01 < modes.zeta[j] < 0.06
        # dominant: at least three times the receptance peak of any other mode in that direction
        others = np.delete(peak, j)[np.abs(np.delete(modes.direction[:, d], j)) > 0.5]
        assert peak[j] > 3 * others.max()
        # the exported mode's peak 1/(2 k zeta) is the FRF's own to 5 %
        assert peak[j] == pytest.approx(mag.max(), rel=0.05)


def test_exported_modes_reproduce_the_frf_with_non_proportional_damping():
    # joint damping is not proportional to stiffness: the modes are complex, and their real
    # projection drops only the small imaginary part of each residue
    mdl = seed_machine()
    h = mdl.frf(*TOOL_TIP, FINE)
    g = mdl.modes(*TOOL_TIP, f_max=20000.0).receptance(2 * np.pi * FINE)
    for d in (0, 1):
        err = np.abs(g[:, d, d] - h[:, d, d]).max() / np.abs(h[:, d, d]).max()
        assert err < 0.10, err


def test_exported_modes_feed_the_lobe_methods():
    # the seed paper's cut (one-flute D8 slot, Kt = 796, Kr = 168 N/mm^2) on the seed machine:
    # ZOA from the exported modes against ZOA from the model's own receptance (the FRF path of
    # the same method, no modes involved)
    mdl = seed_machine()
    tool = Tool(diameter=0.008, flutes=1, helix=0.0, pitch=np.array([2 * np.pi]))
    law = CutLaw(K_t=796e6, K_r=168e6)
    cut = Cut(radial_depth=0.008, feed_per_tooth=2e-4, down_milling=True)
    modes = mdl.modes(*TOOL_TIP, f_max=6000.0)
    in_plane = np.linalg.norm(modes.direction[:, :2], axis=1) > 0.5
    machine = ModalSet(modes.omega_n[in_plane], modes.zeta[in_plane], modes.stiffness[in_plane],
                       modes.direction[in_plane])
    freq = np.linspace(0.0, 8000.0, 8001)
    h = mdl.frf(*TOOL_TIP, freq)
    frfs = tuple(Frf("xy"[e], "xy"[r], freq, h[:, r, e]) for r in (0, 1) for e in (0, 1))
    omega = np.linspace(15000, 20000, 101) * 2 * np.pi / 60
    by_modes = compute_lobes(MillingSystem(tool, law, machine, None, cut=cut), omega, 0.02, "zoa")
    by_frf = compute_lobes(MillingSystem(tool, law, ModalSet.concatenate(), None, frf=frfs, cut=cut),
                           omega, 0.02, "zoa")
    a, b = by_modes.depth_limit, by_frf.depth_limit
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    # the exported modes match the receptance to ~6 % of its peak (test above), most of it off
    # resonance; the limit depends on the negative real part of the receptance near the peak,
    # which the cutter mode carries almost alone: 0.3 % median, 1.8 % worst here, judged at 3 %
    # and 8 % (a mode shifted by 1 % in frequency would move the lobes by more)
    rel = np.abs(a - b) / b
    assert np.median(rel) < 0.03 and rel.max() < 0.08, (np.median(rel), rel.max())
    # chatter at the dominant mode: within about 5 % of 2834 Hz wherever the limit is set
    assert np.all(np.abs(by_modes.chatter_freq - 2834.0) < 150.0)
    # of the order of the seed paper's nominal model (2834 Hz, 1e7 N/m, 3 %): same limit within 2x
    nominal = ModalSet(np.full(2, 2 * np.pi * 2834.0), np.full(2, 0.03), np.full(2, 1e7), np.eye(3)[:2])
    ref = compute_lobes(MillingSystem(tool, law, nominal, None, cut=cut), omega, 0.02, "zoa").depth_limit
    assert 0.5 < np.min(a) / np.min(ref) < 2.0
