"""Finite-element workpiece: beam theory limits, a direct harmonic solve as second method, the
seed paper's T-bar effect, heat conduction against the analytic 1-D solution, many modes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from solver import spec
from solver.dynamics.build import assemble_system, fit_thermal, reduce_workpiece
from solver.dynamics import fe_thermal as ft
from solver.dynamics import fe_workpiece as fw
from solver.errors import InvalidInputError
from solver.simulate import simulate_cut
from solver.stability import LobeOptions, compute_lobes

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"
T_BAR_EXAMPLE = EXAMPLES / "simulate_seed_t_bar_140mm.json"

E, NU, RHO = 71.7e9, 0.33, 2810.0
KAPPA, CV = 130.0, 960.0
ALU = fw.Material(E, NU, RHO, rayleigh_alpha=90.0, rayleigh_beta=1.5e-6, conductivity=KAPPA, specific_heat=CV)
#: slender square cantilever, L/a = 20: shear and 3-D clamping effects stay below 0.5 % of
#: Euler-Bernoulli, so the beam formulas are a reference to that level
L_BEAM, A_BEAM = 0.100, 0.005


def beam(h: float, a: float = A_BEAM) -> fw.TBar:
    return fw.TBar(bar_height=L_BEAM, bar_width=a, bar_depth=a, base_thickness=0.0, element_size=h)


def rpm(n: float) -> float:
    return n * 2 * np.pi / 60


# ------------------------------------------------------------------------------ beam limits
def test_cantilever_first_bending_frequency_converges_to_euler_bernoulli():
    inertia, area = A_BEAM**4 / 12, A_BEAM**2
    f_eb = 1.875104**2 * math.sqrt(E * inertia / (RHO * area * L_BEAM**4)) / (2 * np.pi)
    errors = []
    for h in (0.010, 0.005, 0.0025):
        r = fw.workpiece_modes(beam(h), ALU, modes_kept=4, cut_radius=0.01)
        # the square section bends alike in x and y: the first two modes are the pair
        assert r.freq[1] == pytest.approx(r.freq[0], rel=1e-6)
        errors.append(r.freq[0] / f_eb - 1)
    # the stiffness of a conforming mesh falls as it refines: from above, monotonically
    assert errors[0] > errors[1] > errors[2] > 0
    # quadratic elements: the error falls by about 2x per halving here, towards the ~0.1 %
    # that shear and the 3-D clamp add to Euler-Bernoulli at L/a = 20
    assert errors[1] < 0.6 * errors[0] and errors[2] < 0.6 * errors[1]
    assert errors[2] < 0.005


def test_cantilever_tip_stiffness_matches_3EI_over_L3():
    inertia = A_BEAM**4 / 12
    k_beam = 3 * E * inertia / L_BEAM**3
    g = beam(0.0025)
    # the load spread over the tip face, as beam theory assumes (cut radius covers the face)
    G0 = fw.harmonic_receptance(g, ALU, [0.0], cut_radius=0.01)[0].real
    k_fe = 1.0 / G0[0, 0]
    # shear deflection (Timoshenko, ~0.2 % at L/a = 20) and the 3-D clamp make the body softer
    # than 3EI/L^3 by well under 1 %; the quadratic mesh is converged to ~0.3 %
    assert k_fe == pytest.approx(k_beam, rel=0.01)
    assert 1.0 / G0[1, 1] == pytest.approx(k_fe, rel=1e-6)  # square section: same both ways


def test_fast_assembly_equals_plain_scikit_fem_assembly():
    from skfem import Basis, BilinearForm, ElementHex2, ElementVector, asm
    from skfem.helpers import dot
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    # a small T (flange elements of another shape than the bar's) keeps plain assembly quick
    g = fw.TBar(bar_height=0.02, bar_width=0.01, bar_depth=0.01, base_width=0.03,
                base_thickness=0.01, element_size=0.01)
    mesh, sb = fw.mesh_and_basis(g)
    lam, mu = lame_parameters(E, NU)

    @BilinearForm
    def mass(u, v, w):
        return RHO * dot(u, v)

    K, M = fw.assemble(mesh, sb, (linear_elasticity(lam, mu), mass), vector=True)
    vb = Basis(mesh, ElementVector(ElementHex2()))
    K_ref, M_ref = asm(linear_elasticity(lam, mu), vb), asm(mass, vb)
    assert abs(K - K_ref).max() <= 1e-10 * abs(K_ref).max()
    assert abs(M - M_ref).max() <= 1e-10 * abs(M_ref).max()


# ------------------------------------------------------------------- modal vs direct solve
def test_modal_receptance_matches_direct_harmonic_solve():
    g = fw.TBar(bar_height=0.14, bar_width=0.01)
    r10 = fw.workpiece_modes(g, ALU, modes_kept=10, cut_radius=0.004)
    r30 = fw.workpiece_modes(g, ALU, modes_kept=30, cut_radius=0.004)
    f1, f2 = r30.freq[0], r30.freq[1]
    near = 2 * np.pi * np.array([0.95 * f1, f1, 1.05 * f1])
    far = 2 * np.pi * np.array([0.0, 0.5 * f1, 0.97 * f2, f2])
    w = np.concatenate([near, far])
    direct = fw.harmonic_receptance(g, ALU, w, cut_radius=0.004)

    def error(r):  # feed angle 0: tool frame = workpiece frame
        m = r.modes.receptance(w)
        return np.linalg.norm(m - direct, axis=(1, 2)) / np.linalg.norm(direct, axis=(1, 2))

    e10, e30 = error(r10), error(r30)
    # around the first mode it dominates: the modes left out (their residual compliance, a few
    # per cent of the static one) weigh below 1 %
    assert np.all(e30[:3] < 0.01), e30
    # elsewhere (statically, below and at the weakly participating second mode) the residual
    # shows, and keeping more modes must shrink it: the truncation converges to the direct solve
    assert np.all(e30[3:] < 0.9 * e10[3:]), (e10, e30)
    assert np.all(e30 < 0.15)
    yy_d = direct[:, 1, 1]
    # at resonance the response lags by 90 deg: the Rayleigh damping maps to the modal zeta
    assert abs(yy_d[1].real) < 0.02 * abs(yy_d[1].imag)
    zeta1 = fw.rayleigh_zeta(ALU, np.array([near[1]]))[0]
    assert r30.modes.zeta[0] == pytest.approx(zeta1, rel=1e-12)


def test_feed_angle_rotates_the_mode_directions_into_the_tool_frame():
    g = fw.TBar(bar_height=0.14, bar_width=0.01)
    along = fw.workpiece_modes(g, ALU, rotation=0.0)
    across = fw.workpiece_modes(g, ALU, rotation=math.pi / 2)
    # the bar bends across its width (workpiece y): along the feed it is the tool y, across the
    # bar the tool x
    assert abs(along.modes.direction[0, 1]) == pytest.approx(1.0, abs=1e-3)
    assert abs(across.modes.direction[0, 0]) == pytest.approx(1.0, abs=1e-3)
    np.testing.assert_allclose(along.modes.stiffness, across.modes.stiffness, rtol=1e-12)


# --------------------------------------------------------------------- the seed paper's T-bar
def test_t_bar_140mm_has_the_low_compliant_mode_of_the_seed_paper_and_60mm_stays_stiff():
    tall = fw.workpiece_modes(fw.TBar(0.14, 0.01), ALU)
    short = fw.workpiece_modes(fw.TBar(0.06, 0.01), ALU)
    # the paper's chatter at 408 Hz with the 140 mm x 10 mm bar; its flange and clamping are not
    # given, so 10 % is the agreement to expect from a nominal geometry
    assert tall.freq[0] == pytest.approx(408.0, rel=0.10)
    # a cantilever plate 10 mm thick, 100 mm deep: k1 = w1^2 m / 4 of the bar within 30 % (the
    # flange adds compliance, the plate's Poisson stiffening removes some)
    m_bar = RHO * 0.14 * 0.01 * 0.1
    assert tall.modes.stiffness[0] == pytest.approx((2 * np.pi * tall.freq[0]) ** 2 * m_bar / 4, rel=0.3)
    # bending frequency ~ 1/H^2: the 60 mm bar is several times higher and >10x stiffer
    assert short.freq[0] > 4 * tall.freq[0]
    assert short.modes.stiffness[0] > 10 * tall.modes.stiffness[0]


def _t_bar_request(height_mm: float, revolutions: int) -> spec.SimulationRequest:
    data = json.loads(T_BAR_EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"]["geometry"]["bar_height_mm"] = height_mm
    data["revolutions"] = revolutions
    return spec.SimulationRequest.model_validate(data)


def _simulate(req: spec.SimulationRequest):
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    return simulate_cut(system, rpm(req.spindle_speed_rpm), req.axial_depth_mm * 1e-3,
                        revolutions=req.revolutions, sample_rate=req.sample_rate_hz, surface="angular")


def test_simulated_cut_chatters_at_the_workpiece_mode_with_140mm_bar_and_not_with_60mm():
    tall = _t_bar_request(140.0, 60)
    f_wp = fw.workpiece_modes(fw.TBar(0.14, 0.01), ALU).freq[0]
    res = _simulate(tall)
    assert not res.stable
    chatter = [p for p in res.peaks if p.kind == "chatter"]
    top = max(chatter, key=lambda p: p.amplitude)
    # the highest chatter peak sits at the workpiece mode, not at the 2834 Hz spindle mode;
    # 5 % covers the shift of the chatter frequency from the natural frequency
    assert top.freq == pytest.approx(f_wp, rel=0.05)
    assert _simulate(_t_bar_request(60.0, 60)).stable
    rigid = tall.model_copy(update={"system": tall.system.model_copy(update={"workpiece": None})})
    # the same cut on a rigid workpiece is stable (the paper's first example)
    assert _simulate(rigid).stable


def test_lobes_with_the_fe_workpiece_agree_with_the_simulation():
    req = _t_bar_request(140.0, 60)
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    lobes = compute_lobes(system, np.array([rpm(16400.0)]), 3e-3, "sdm", LobeOptions(discretization=30))
    f_wp = system.workpiece.omega_n[0] / (2 * np.pi)
    # the simulated 0.5 mm chatters: the semi-discretization limit lies below it, near the mode
    assert lobes.depth_limit[0] < 0.5e-3
    assert lobes.chatter_freq[0] == pytest.approx(f_wp, rel=0.05)
    rigid = assemble_system(spec.system_to_si(req.system.model_copy(update={"workpiece": None}), req.operation))
    assert compute_lobes(rigid, np.array([rpm(16400.0)]), 3e-3, "sdm",
                         LobeOptions(discretization=30)).depth_limit[0] > 0.5e-3


# ------------------------------------------------------------------------------- many modes
def test_thirty_fe_modes_work_in_lobes_and_simulation():
    data = json.loads(T_BAR_EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"]["modes_kept"] = 30
    req = spec.SimulationRequest.model_validate({**data, "revolutions": 20})
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    assert system.workpiece.count >= 20
    speeds = np.array([rpm(16400.0), rpm(17000.0)])
    few = assemble_system(spec.system_to_si(_t_bar_request(140.0, 20).system, req.operation))
    for method in ("sdm", "zoa"):
        many = compute_lobes(system, speeds, 3e-3, method, LobeOptions(discretization=30))
        ten = compute_lobes(few, speeds, 3e-3, method, LobeOptions(discretization=30))
        assert np.all(np.isfinite(many.depth_limit))
        # the modes above the tenth (> 8 kHz) barely move the limit set by the 410 Hz mode
        np.testing.assert_allclose(many.depth_limit, ten.depth_limit, rtol=0.03)
    res = simulate_cut(system, rpm(16400.0), 0.5e-3, revolutions=20, surface="angular")
    assert np.all(np.isfinite(res.force)) and np.all(np.isfinite(res.workpiece_displacement))


def test_system_to_si_converts_without_solving(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("system_to_si ran the finite-element solver")

    monkeypatch.setattr(fw, "workpiece_modes", refuse)
    monkeypatch.setattr(fw, "elastic_model", refuse)
    monkeypatch.setattr(ft, "lumped_thermal_model", refuse)
    req = _t_bar_request(140.0, 20)
    si = spec.system_to_si(req.system, req.operation)
    # the SI description of the workpiece: the 140 mm bar in metres, the material in pascals,
    # the cut radius the tool's by default; no modes yet
    wp = si.workpiece_fe
    assert isinstance(wp.geometry, fw.TBar) and wp.geometry.bar_height == pytest.approx(0.140, rel=1e-12)
    assert wp.material.youngs_modulus == pytest.approx(req.system.workpiece.material.youngs_modulus_gpa * 1e9,
                                                       rel=1e-12)
    assert wp.cut_radius == pytest.approx(0.5 * req.system.tool.diameter_mm * 1e-3, rel=1e-12)
    assert wp.modes_kept == req.system.workpiece.modes_kept
    assert si.workpiece.count == len(req.system.workpiece.modes)
    # the numerics refuse a system whose workpiece is not reduced
    from solver.stability import build_problem

    with pytest.raises(ValueError, match="assemble_system"):
        build_problem(si)
    from solver.simulate import simulate_cut

    with pytest.raises(ValueError, match="assemble_system"):
        simulate_cut(si, 1000.0, 1e-3, revolutions=2)


def test_system_to_si_is_cached_by_geometry():
    req = _t_bar_request(140.0, 20)
    first = assemble_system(spec.system_to_si(req.system, req.operation))
    solves = (fw.elastic_model.cache_info().misses, fw._eigen.cache_info().misses)
    again = assemble_system(spec.system_to_si(req.system, req.operation))
    # a repeated conversion neither reassembles nor solves again, and gives the same modes
    assert (fw.elastic_model.cache_info().misses, fw._eigen.cache_info().misses) == solves
    np.testing.assert_array_equal(again.workpiece.omega_n, first.workpiece.omega_n)
    # another cut point on the same part reuses the eigenvectors
    moved = req.system.workpiece.model_copy(update={"cut_point_mm": [20.0, 0.0, 0.0]})
    reduce_workpiece(spec.fe_workpiece_to_si(moved, 8e-3))
    assert fw._eigen.cache_info().misses == solves[1]


# ------------------------------------------------------------------------------ thermal
def test_heat_conduction_matches_the_1d_bar_steady_state_and_time_scales():
    a = 0.01
    g = fw.TBar(bar_height=L_BEAM, bar_width=a, bar_depth=a, base_thickness=0.0, element_size=0.005)
    alpha = KAPPA / (RHO * CV)
    # heat over the whole top face of an insulated bar held at 0 at its root: exactly 1-D
    r = ft.thermal_response(g, ALU, cut_radius=0.01)
    # the linear steady profile and the mean time are integrated exactly by quadratic elements
    assert r.resistance == pytest.approx(L_BEAM / (KAPPA * a * a), rel=1e-9)
    assert r.mean_time == pytest.approx(L_BEAM**2 / (3 * alpha), rel=1e-9)
    tau1 = 4 * L_BEAM**2 / (np.pi**2 * alpha)
    assert r.slowest_time_constant == pytest.approx(tau1, rel=1e-4)
    t = np.linspace(0.0, tau1, 801)
    fe = ft.edge_temperature(g, ALU, t, 1.0, cut_radius=0.01, preheat=25.0)
    n = np.arange(1, 400)[:, None]
    series = r.resistance * (1 - np.sum(8 / ((2 * n - 1) ** 2 * np.pi**2)
                                        * np.exp(-((2 * n - 1) ** 2) * t[None, :] / tau1), axis=0))
    i = t > 0.05 * tau1
    # backward Euler with tau1/800 steps: its first-order error decays with time and is 0.3 %
    # at 0.05 tau1 (0.7 % at 0.02 tau1: halving the step halves it)
    np.testing.assert_allclose(fe.temperature[i] - 25.0, series[i], rtol=0.005)
    assert fe.temperature[0] == 25.0


def test_lumped_model_reproduces_the_fe_edge_temperature_at_the_end_of_the_cut():
    g = fw.TBar(0.14, 0.01)
    duration = 0.8
    lm = ft.lumped_thermal_model(g, ALU, heat_fraction=0.2, duration=duration)
    fe = ft.edge_temperature(g, ALU, np.linspace(0.0, duration, 201), 50.0, preheat=0.0).temperature[-1]
    lumped = 50.0 / lm.conductance * (1 - math.exp(-duration * lm.conductance / lm.heat_capacity))
    assert lumped == pytest.approx(fe, rel=1e-9)
    long = ft.lumped_thermal_model(g, ALU, heat_fraction=0.2)
    # the same steady state; over long times the heat reaches the whole part: a larger capacity
    assert long.conductance == pytest.approx(lm.conductance, rel=1e-12)
    assert long.heat_capacity > lm.heat_capacity


# --------------------------------------------------------------------------- validation
def _system_data() -> dict:
    return json.loads(T_BAR_EXAMPLE.read_text(encoding="utf-8"))["system"]


@pytest.mark.parametrize("change, fragment", [
    (lambda w: w.pop("material"), "both geometry and material"),
    (lambda w: w["geometry"].update(base_width_mm=5.0), "base_width_mm"),
    (lambda w: w["geometry"].update(bar_height_mm=-1.0), "bar_height_mm"),
    (lambda w: w["material"].update(poisson_ratio=0.5), "poisson_ratio"),
    (lambda w: w.update(modes_kept=0), "modes_kept"),
    (lambda w: w["geometry"].update(colour="red"), "colour"),
])
def test_bad_fe_workpiece_specs_are_rejected_with_the_field(change, fragment):
    data = _system_data()
    change(data["workpiece"])
    with pytest.raises(ValidationError, match=fragment):
        spec.System.model_validate(data)


def test_overdamping_rayleigh_coefficients_are_an_input_error():
    wet = fw.Material(E, NU, RHO, rayleigh_alpha=1e5, rayleigh_beta=0.0)
    with pytest.raises(InvalidInputError, match="rayleigh"):
        fw.workpiece_modes(fw.TBar(0.14, 0.01), wet)


def test_too_fine_a_mesh_is_an_input_error():
    with pytest.raises(InvalidInputError, match="element_size"):
        fw.t_bar_mesh(fw.TBar(0.14, 0.01, element_size=1e-4))


def test_tiny_meshes_and_absurd_element_sizes_give_modes_or_an_input_error():
    tiny = fw.TBar(0.02, 0.01, bar_depth=0.01, base_thickness=0.0, element_size=0.02)
    light = fw.Material(E, NU, RHO, rayleigh_alpha=90.0, rayleigh_beta=0.0)
    r = fw.workpiece_modes(tiny, light, modes_kept=200)
    # one element: every mode of the 54 free dofs is available (those moving the cut point)
    assert 10 <= r.modes.count <= 54 and np.all(np.diff(r.freq) >= 0)
    # with beta K the modes above the first overdamped one (here > 100 kHz) are dropped
    damped = fw.workpiece_modes(tiny, ALU, modes_kept=200)
    assert 1 <= damped.modes.count < r.modes.count and np.all(damped.modes.zeta < 1)
    np.testing.assert_allclose(damped.freq, r.freq[:damped.modes.count], rtol=1e-9)
    with pytest.raises(InvalidInputError, match="element_size"):
        fw.t_bar_mesh(fw.TBar(0.14, 0.01, element_size=1e-300))


def test_simulation_with_fe_heat_conduction_follows_the_cut_power():
    from solver.api import solve_simulation

    data = json.loads(T_BAR_EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"]["geometry"]["bar_height_mm"] = 60.0  # a stable cut
    data.update(revolutions=120, ramp_revolutions=0, record=["temperature_degc"],
                thermal={"heat_fraction": 0.2})
    req = spec.SimulationRequest.model_validate(data)
    duration = req.revolutions * 60.0 / req.spindle_speed_rpm
    g = fw.TBar(0.06, 0.01)
    fe_wp = spec.system_to_si(req.system, req.operation).workpiece_fe
    assert fit_thermal(fe_wp, 0.2, duration) == ft.lumped_thermal_model(g, ALU, 0.2, duration=duration)
    res = solve_simulation(req)
    temp = np.asarray(res.signals["temperature_degc"])
    # a slot: the mean cutting power is the specific energy times the removal rate,
    # K_t a_p a_e f_z f_tooth (no edge force here)
    op = req.operation
    power = (req.system.cutting.kt_n_per_mm2 * 1e6 * req.axial_depth_mm * 1e-3 * op.radial_depth_mm * 1e-3
             * op.feed_per_tooth_mm * 1e-3 * req.spindle_speed_rpm / 60.0)
    expected = ft.edge_temperature(g, ALU, np.linspace(0.0, duration, 201), 0.2 * power,
                                   preheat=op.workpiece_temperature_degc).temperature[-1]
    # the lumped balance is fitted to the finite-element response to a constant heat input at
    # the end of the run; the once-per-tooth ripple of the power averages out to ~1 %
    assert temp[-1] - temp[0] == pytest.approx(expected - op.workpiece_temperature_degc, rel=0.03)
    # still heating at the end: the run is short against the mean time of the part (~100 s)
    assert temp[-1] > temp[temp.size // 2] > temp[0]


def test_fe_thermal_needs_a_geometry_or_lumped_values():
    data = json.loads(T_BAR_EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"] = None
    data["thermal"] = {"heat_fraction": 0.2}
    with pytest.raises(ValidationError, match="finite-element geometry"):
        spec.SimulationRequest.model_validate(data)
    data["thermal"] = {"heat_fraction": 0.2, "heat_capacity_j_per_k": 100.0}
    with pytest.raises(ValidationError, match="or neither"):
        spec.SimulationRequest.model_validate(data)


def test_a_cut_point_on_the_side_of_the_bar_loads_the_side_face():
    g = fw.TBar(0.14, 0.01)
    side = fw.cut_region(g, (0.0, 0.005, -0.02), 0.004)
    top = fw.cut_region(g, (0.0, 0.0, 0.0), 0.004)
    # the loaded region lies on the face the point is on, centred near the point
    assert side.centroid[1] == pytest.approx(0.005, abs=1e-12)
    assert side.centroid[2] == pytest.approx(-0.02, abs=0.005)
    assert top.centroid[2] == pytest.approx(0.0, abs=1e-12)
    # lower on the bar the first bending mode moves less: a stiffer modal stiffness there
    k_side = fw.workpiece_modes(g, ALU, cut_point=(0.0, 0.005, -0.02)).modes.stiffness[0]
    k_top = fw.workpiece_modes(g, ALU).modes.stiffness[0]
    assert k_side > 1.2 * k_top


def test_lobe_example_the_140mm_bar_cuts_a_deep_workpiece_lobe_the_60mm_bar_does_not():
    from solver.api import solve_lobes

    data = json.loads((EXAMPLES / "lobes_seed_t_bar_60mm.json").read_text(encoding="utf-8"))
    short = solve_lobes(spec.LobeRequest.model_validate(data))
    data["system"]["workpiece"]["geometry"]["bar_height_mm"] = 140.0
    tall = solve_lobes(spec.LobeRequest.model_validate(data))

    def limits(res):
        return [(p.axial_depth_limit_mm, p.chatter_frequency_hz) for p in res.boundary
                if p.axial_depth_limit_mm is not None]

    # 60 mm: the spindle mode (2834 Hz) still sets every limit, all above the paper's 0.5 mm
    assert all(d > 1.0 and 2000 < f < 3500 for d, f in limits(short))
    # 140 mm: a pocket below 0.5 mm around 16-17k rpm, chattering at the ~410 Hz workpiece mode
    d_min, f_min = min(limits(tall))
    assert d_min < 0.5
    assert f_min == pytest.approx(410.0, rel=0.1)


def test_with_every_mode_kept_the_modal_receptance_is_the_direct_solve_exactly():
    # one quadratic element (54 free dofs): every mode fits in the reduction, so the modal sum
    # and the direct solve of (K + i w C - w^2 M) u = f must agree to rounding, at any frequency
    tiny = fw.TBar(0.02, 0.01, bar_depth=0.01, base_thickness=0.0, element_size=0.02)
    mat = fw.Material(E, NU, RHO, rayleigh_alpha=300.0, rayleigh_beta=1e-8)
    r = fw.workpiece_modes(tiny, mat, modes_kept=54, cut_radius=0.01)
    assert r.dofs == 54
    w = 2 * np.pi * np.array([0.0, 0.3 * r.freq[0], r.freq[0], 1.7 * r.freq[1], 2.0 * r.freq[-1]])
    direct = fw.harmonic_receptance(tiny, mat, w, cut_radius=0.01)
    modal = r.modes.receptance(w)
    rel = np.linalg.norm(modal - direct, axis=(1, 2)) / np.linalg.norm(direct, axis=(1, 2))
    assert np.all(rel < 1e-8), rel


# ------------------------------------------------------------------ block and imported meshes
WALL = fw.Wall(length=0.120, height=0.040, thickness=0.003)  # clamped at its bottom face


def _wall_frequencies(count: int = 3) -> np.ndarray:
    _, _, K, M = fw._state_matrices(WALL, ALU, fw.wall_mesh(WALL))
    return fw.lowest_modes(K, M, count)[0] / (2 * np.pi)


def _frequencies(geometry, count: int = 3) -> np.ndarray:
    m = fw.elastic_model(geometry, ALU)
    return fw.lowest_modes(m.K, m.M, count)[0] / (2 * np.pi)


def test_slender_block_bends_as_euler_bernoulli():
    a, length = 0.010, 0.100
    f = _frequencies(fw.Block(length=a, width=a, height=length, element_size=0.005), 2)
    f_eb = 1.8751**2 / (2 * np.pi * length**2) * math.sqrt(E * a**2 / 12 / RHO)
    np.testing.assert_allclose(f, f_eb, rtol=5e-3)  # square section: two equal bending modes
    assert f[1] - f[0] < 1e-6 * f[0]


def test_block_modes_converge_with_the_mesh():
    coarse = _frequencies(fw.Block(length=0.060, width=0.040, height=0.020, element_size=0.010))
    fine = _frequencies(fw.Block(length=0.060, width=0.040, height=0.020, element_size=0.005))
    assert np.all(fine <= coarse * (1 + 1e-9))  # a conforming refinement only softens
    np.testing.assert_allclose(coarse, fine, rtol=1e-2)


def test_block_geometry_through_the_request_model():
    wp = spec.Workpiece.model_validate({
        "geometry": {"kind": "block", "length_mm": 60, "width_mm": 40, "height_mm": 20},
        "material": {"youngs_modulus_gpa": 71.7, "poisson_ratio": 0.33, "density_kg_per_m3": 2810},
        "modes_kept": 4,
    })
    modes = reduce_workpiece(spec.fe_workpiece_to_si(wp, 0.012))
    direct = fw.workpiece_modes(fw.Block(0.060, 0.040, 0.020), fw.Material(E, NU, RHO, 90.0, 1.5e-6),
                                (0.0, 0.0, 0.0), 4, 0.006)
    np.testing.assert_allclose(modes.omega_n, direct.modes.omega_n, rtol=1e-12)
    np.testing.assert_allclose(modes.stiffness, direct.modes.stiffness, rtol=1e-12)


def _write_hex_wall(path: Path, clamp_set: str | None = "table") -> None:
    """The wall's own hexahedral mesh (mm) in gmsh format, its bottom quads a physical group."""
    import meshio
    from skfem.io.meshio import to_meshio

    mesh = fw.wall_mesh(WALL)
    m = to_meshio(mesh)
    hexes = m.cells_dict["hexahedron"]
    cells, physical, field_data = [("hexahedron", hexes)], [np.ones(len(hexes), dtype=int)], {}
    if clamp_set is not None:
        bottom = mesh.facets[:, mesh.boundary_facets()]
        bottom = bottom[:, np.all(np.isclose(mesh.p[2][bottom], -WALL.height), axis=0)]
        # skfem numbers a quad facet's vertices in tensor order; gmsh wants them around the quad
        cells.append(("quad", bottom[[0, 1, 3, 2]].T))
        physical.append(np.full(bottom.shape[1], 2))
        field_data = {clamp_set: np.array([2, 2])}  # physical group 2, of dimension 2
    out = meshio.Mesh(m.points * 1e3, cells, field_data=field_data,
                      cell_data={"gmsh:physical": physical, "gmsh:geometrical": physical})
    meshio.write(path, out, file_format="gmsh22", binary=False)


def _write_tet_wall(path: Path) -> None:
    """A tetrahedral mesh of the wall, 5 mm in the plane, one layer through the thickness (mm)."""
    import meshio
    from skfem import MeshTet
    from skfem.io.meshio import to_meshio

    mesh = MeshTet.init_tensor(np.linspace(-60, 60, 25), np.linspace(-1.5, 1.5, 2), np.linspace(-40, 0, 9))
    meshio.write(path, to_meshio(mesh))


def test_imported_hex_mesh_of_the_wall_gives_the_walls_modes(tmp_path):
    path = tmp_path / "wall.msh"
    _write_hex_wall(path)
    g = spec.mesh_geometry_to_si(spec.MeshGeometry(kind="mesh", path=str(path), clamped_sets=["table"]))
    # the same elements, read back through meshio: the same frequencies to round-off
    np.testing.assert_allclose(_frequencies(g), _wall_frequencies(), rtol=1e-9)


def test_imported_tet_mesh_of_the_wall_within_half_a_percent(tmp_path):
    path = tmp_path / "wall_tet.vtu"
    _write_tet_wall(path)
    geometry = {"kind": "mesh", "path": str(path), "clamped_plane": {"axis": "z", "coordinate_mm": -40}}
    g = spec.mesh_geometry_to_si(spec.MeshGeometry.model_validate(geometry))
    mesh, _ = fw.mesh_and_basis(g)
    assert mesh.nelements > fw.MAX_ELEMENTS  # quadratic tetrahedra past the hexahedral limit
    # 1152 quadratic tetrahedra against the 48 quadratic hexahedra of the wall: 0.35 % measured
    np.testing.assert_allclose(_frequencies(g), _wall_frequencies(), rtol=5e-3)
    # reduced at the top edge: the first (bending across the wall) mode moves along y there
    wp = fw.workpiece_modes(g, ALU, (0.0, 0.0, 0.0), 4, 0.006)
    assert wp.freq[0] == pytest.approx(_wall_frequencies(1)[0], rel=5e-3)
    assert abs(wp.modes.direction[0, 1]) > 0.99


def test_mesh_without_a_clamped_face_names_the_field(tmp_path):
    path = tmp_path / "wall.msh"
    _write_hex_wall(path, clamp_set=None)
    with pytest.raises(ValidationError, match="clamped_sets"):
        spec.MeshGeometry(kind="mesh", path=str(path))
    with pytest.raises(ValidationError, match=r"clamped_sets\[0\].*a facet set of the mesh"):
        spec.MeshGeometry(kind="mesh", path=str(path), clamped_sets=["table"])
    with pytest.raises(ValidationError, match="clamped_plane"):
        spec.MeshGeometry(kind="mesh", path=str(path), clamped_plane={"axis": "z", "coordinate_mm": -20})
    with pytest.raises(ValidationError, match="workpiece.geometry.path"):
        spec.MeshGeometry(kind="mesh", path=str(tmp_path / "none.vtu"), clamped_sets=["table"])


def test_heat_conduction_in_an_imported_tet_bar_is_exact_for_the_1d_steady_state(tmp_path):
    import meshio
    from skfem import MeshTet
    from skfem.io.meshio import to_meshio

    a = 0.01
    path = tmp_path / "bar.vtu"  # a 10 x 10 x 100 mm bar, top face at z = 0, in mm
    mesh = MeshTet.init_tensor(np.linspace(-5, 5, 3), np.linspace(-5, 5, 3), np.linspace(-100, 0, 11))
    meshio.write(path, to_meshio(mesh))
    g = spec.mesh_geometry_to_si(spec.MeshGeometry(
        kind="mesh", path=str(path), clamped_plane={"axis": "z", "coordinate_mm": -100}))
    alpha = KAPPA / (RHO * CV)
    # heat over the whole top face, root held at 0: quadratic tetrahedra integrate the linear
    # steady profile and the mean time exactly, as the hexahedra do
    r = ft.thermal_response(g, ALU, cut_radius=0.01)
    assert r.resistance == pytest.approx(L_BEAM / (KAPPA * a * a), rel=1e-9)
    assert r.mean_time == pytest.approx(L_BEAM**2 / (3 * alpha), rel=1e-9)


# ------------------------------------------------------------------------- the modal solve
def _small_wall():
    wall = fw.Wall(length=0.120, height=0.040, thickness=0.003, element_size=0.015)
    _, _, K, M = fw._state_matrices(wall, ALU, fw.wall_mesh(wall))
    assert K.shape[0] > 600  # the sparse path, not the dense one
    return K, M


def test_block_lanczos_equals_the_arpack_solve_it_replaced():
    # the previous path for up to 120 modes: one ARPACK shift-invert run about zero on SuperLU's
    # threshold-pivoted factor; the block Lanczos on the diagonally pivoted factor must give the
    # same frequencies and, mode by mode, the same mass-normalised shapes (up to sign)
    import scipy.sparse.linalg as spla

    K, M = _small_wall()
    count = 40
    omega, V = fw.lowest_modes(K, M, count)
    lu = spla.splu(K.tocsc(), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    op = spla.LinearOperator(K.shape, matvec=lu.solve, dtype=float)
    n = K.shape[0]
    w2, U = spla.eigsh(K, k=count, M=M, sigma=0.0, which="LM", OPinv=op, v0=np.full(n, n ** -0.5),
                       ncv=2 * count + 1)
    order = np.argsort(w2)
    w2, U = w2[order], U[:, order]
    np.testing.assert_allclose(omega, np.sqrt(w2), rtol=1e-6)
    assert np.abs(omega / np.sqrt(w2) - 1).max() < 1e-10  # in fact to rounding
    gaps = np.diff(w2) / w2[1:]
    separated = np.concatenate([[gaps[0]], np.minimum(gaps[:-1], gaps[1:]), [gaps[-1]]]) > 1e-6
    overlap = np.abs(np.einsum("ij,ij->j", V, M @ U))
    np.testing.assert_allclose(overlap[separated], 1.0, atol=1e-6)


def test_factorisation_counts_the_eigenvalues_below_the_shift():
    import scipy.linalg as sla

    K, M = _small_wall()
    w2 = sla.eigh(K.toarray(), M.toarray(), eigvals_only=True, subset_by_index=[0, 199])
    for i in (0, 17, 90, 180):
        sigma = 0.5 * (w2[i] + w2[i + 1])
        assert fw._factor(K, M, sigma).below == i + 1


def test_a_mode_lost_by_a_slice_is_caught_by_the_inertia_count(monkeypatch):
    K, M = _small_wall()
    monkeypatch.setattr(fw, "SLICE_MODES", 20)
    real = fw._shift_invert
    calls = []

    def lossy(K, M, sigma, k, factor=None):
        lam, V = real(K, M, sigma, k, factor)
        calls.append(sigma)
        if len(calls) == 3:  # the third slice loses the mode nearest its shift
            return lam[1:], V[:, 1:]
        return lam, V

    monkeypatch.setattr(fw, "_shift_invert", lossy)
    with pytest.raises(RuntimeError, match="the factorisation counts"):
        fw.lowest_modes(K, M, 80)


def test_residual_of_the_slices_modes_is_small_and_flags_a_wrong_pair():
    K, M = _small_wall()
    lam, U = fw._shift_invert(K, M, 0.0, 30)
    assert fw._residual(K, M, lam, U) < 0.1 * fw.MAX_RESIDUAL
    assert fw._residual(K, M, lam * (1 + 1e-2), U) > fw.MAX_RESIDUAL
