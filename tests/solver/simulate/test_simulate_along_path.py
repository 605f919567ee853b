"""Simulation along a pass: a wall that thins as the tool advances, its modes updated between
stretches of the run (solver.simulate.path, solver.simulate.core.simulate_segments)."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest
from pydantic import ValidationError

from solver import spec
from solver.api import solve_simulation
from solver.dynamics import fe_workpiece as fe
from solver.simulate import Segment, simulate_cut, simulate_segments

from _simulate_kit import EXAMPLES, benchmark_system, modes, rpm

#: app/examples/simulate_wall_pass.json: a 80 x 25 x 3 mm wall, cut 0.5 mm deep on its +y face
#: from its middle towards its free end, 8 mm down from the top; at 23400 rpm the atlas limit
#: there falls from beyond 40 mm at x = 0 to 14 mm at x = 10 and 5.5 mm at x = 20 (sdm, this
#: wall's modes): the cut starts stable and ends chattering. Shortened here to 240 revolutions.
PASS_REQUEST = {**json.loads((EXAMPLES / "simulate_wall_pass.json").read_text(encoding="utf-8")), "revolutions": 240}


def _request(**changes) -> dict:
    req = copy.deepcopy(PASS_REQUEST)
    for path, value in changes.items():
        node = req
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = value
    return req


@pytest.fixture(scope="module")
def along_pass() -> spec.SimulationResult:
    return solve_simulation(spec.SimulationRequest.model_validate(PASS_REQUEST))


def test_pass_starts_stable_and_ends_chattering(along_pass):
    segs = along_pass.path_segments
    assert len(segs) == 12
    # the tool advances 0.1 mm per revolution, 2 mm per stretch, from x = 0
    x = np.array([s.position_mm[0] for s in segs])
    assert np.all(np.diff(x) > 0) and x[-1] == pytest.approx(22.9, abs=0.05)
    assert all(s.wall_thickness_mm == pytest.approx(2.5) for s in segs)
    # the wall's first mode moves as the material goes and the contact nears the free end
    first = np.array([s.workpiece_modes[0].frequency_hz for s in segs])
    assert first[-1] > first[0]
    assert segs[0].sims_ratio < 0.10 and not segs[0].chatter
    assert segs[-1].sims_ratio > 0.10 and segs[-1].chatter
    assert segs[-1].force_chatter_frequency_hz is not None
    # the vibration (the surface's waviness) grows once the cut chatters
    assert segs[-1].vibration_rms_um > 1.3 * segs[0].vibration_rms_um
    assert not along_pass.stable


def test_pass_surface_is_the_whole_run(along_pass):
    assert along_pass.surface is not None and along_pass.surface.walls
    assert along_pass.surface.x_mm[-1] > 20.0


def test_segmented_run_equals_one_run_with_the_same_modes():
    wp = modes((1500.0, 0.02, 3e6, (0, 1, 0)))
    system = dataclasses.replace(benchmark_system(), workpiece=wp)
    one = simulate_cut(system, rpm(5000), 1e-3, revolutions=60)
    many = simulate_segments(system, rpm(5000), 1e-3, [Segment(7, wp), Segment(23, wp), Segment(30, wp)])
    for f in dataclasses.fields(one):
        a, b = getattr(one, f.name), getattr(many.result, f.name)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b), f.name
    assert [s.end_revolution for s in many.segments] == [7, 30, 60]


def test_segmented_run_on_a_rigid_workpiece_equals_one_run():
    system = benchmark_system()
    empty = modes()
    one = simulate_cut(system, rpm(5000), 1e-3, revolutions=40, surface="dexel")
    many = simulate_segments(system, rpm(5000), 1e-3, [Segment(10, empty, enter=lambda q: q) for _ in range(4)])
    assert np.array_equal(one.force, many.result.force)
    assert np.array_equal(one.tool_displacement, many.result.tool_displacement)
    for a, b in zip(one.surface.walls, many.result.surface.walls):
        assert np.array_equal(a.deviation, b.deviation)


def test_projection_onto_the_same_state_is_the_identity():
    wall = fe.Wall(length=0.08, height=0.025, thickness=0.003)
    mat = fe.Material(youngs_modulus=71.7e9, poisson_ratio=0.33, density=2810.0, rayleigh_alpha=90.0,
                      rayleigh_beta=1.5e-6)
    removed = (fe.Box((0.0, 0.001, -0.008), (0.01, 0.0015, 0.0)),)
    mesh = fe.wall_mesh(wall, removed)
    solved = fe.solve_state(wall, mat, removed, mesh=mesh, modes_kept=4)
    contact = fe.Contact(normal_axis=1, normal_sign=1, center=(0.01, 0.0, 0.0), radius=0.005, z_range=(-0.008, 0.0))
    basis = fe.reduce_state(solved, mat, contact)
    q = np.array([[1e-6, 2e-3], [-3e-7, 5e-4], [2e-7, -1e-3], [4e-8, 1e-4]])[: basis.state.modes.count]
    assert np.allclose(fe.project_modal_state(basis, basis, q), q, rtol=1e-9, atol=0)


def test_projection_to_another_contact_keeps_the_field():
    # same state, contact moved: the mass-normalised coordinates are unchanged, the reduced ones
    # scale by the ratio of the modal amplitudes at the two contacts
    wall = fe.Wall(length=0.08, height=0.025, thickness=0.003)
    mat = fe.Material(youngs_modulus=71.7e9, poisson_ratio=0.33, density=2810.0, rayleigh_alpha=90.0,
                      rayleigh_beta=1.5e-6)
    solved = fe.solve_state(wall, mat, (), mesh=fe.wall_mesh(wall), modes_kept=3)
    at = [fe.reduce_state(solved, mat, fe.Contact(1, 1, (x, 0.0, 0.0), 0.005, (-0.008, 0.0))) for x in (0.0, 0.03)]
    n = min(b.state.modes.count for b in at)
    assert n == at[0].state.modes.count == at[1].state.modes.count
    q = np.linspace(1.0, 2.0, 2 * n).reshape(n, 2) * 1e-6
    moved = fe.project_modal_state(at[0], at[1], q)
    assert np.allclose(moved, q / at[0].amplitude[:, None] * at[1].amplitude[:, None], rtol=1e-9)


@pytest.mark.parametrize("changes, field", [
    ({"revolutions": 400}, "revolutions"),
    ({"toolpath.passes.0.radial_depth_mm": 0.6}, "toolpath.passes[0].radial_depth_mm"),
    ({"toolpath.passes.0.axial_depth_mm": 6}, "toolpath.passes[0].axial_depth_mm"),
    ({"toolpath.passes.0.to_mm": [50, 0]}, "toolpath.passes[0].to_mm"),
    ({"toolpath.passes": []}, "toolpath.passes"),
    ({"toolpath.update_every_revolutions": 0}, "toolpath.update_every_revolutions"),
    ({"system.workpiece": {"modes": []}}, "system.workpiece"),
])
def test_bad_paths_name_the_field(changes, field):
    with pytest.raises(ValidationError) as err:
        spec.SimulationRequest.model_validate(_request(**changes))
    assert field in str(err.value)


@pytest.mark.parametrize("stretch, stable", [(0, True), (-1, False)])
def test_each_end_of_the_pass_alone_agrees(along_pass, stretch, stable):
    # the same cut on a fixed workpiece with the modes of the first or the last stretch: the
    # verdict of the stretch is the verdict of a plain run on its modes
    req = _request(revolutions=120, ramp_revolutions=12)
    del req["toolpath"]
    modes_ = [m.model_dump() for m in along_pass.path_segments[stretch].workpiece_modes]
    req["system"]["workpiece"] = {"modes": modes_}
    assert solve_simulation(spec.SimulationRequest.model_validate(req)).stable is stable


class _FixedHeat:
    """A stretch-wise heat model with a given edge temperature and workpiece offset; it records
    the energies it is handed."""

    def __init__(self, edge, offset):
        self.edge, self.offset, self.energies, self.durations = edge, np.asarray(offset, float), [], []

    def state(self, k):
        return self.edge, self.offset

    def advance(self, k, energy, duration):
        self.energies.append(energy)
        self.durations.append(duration)


def test_cutting_energy_handed_to_the_heat_model_is_the_lumped_balance_s():
    # the kernel's lumped balance with all the power into a capacity C and no conductance rises
    # by E / C: the energy summed stretch by stretch must be that rise times C
    from solver.simulate import ThermalModel

    system = benchmark_system()
    lumped = simulate_cut(system, rpm(5000), 1e-3, revolutions=40, thermal=ThermalModel(1.0, 2.0, 0.0))
    heat = _FixedHeat(system.cut.temperature, np.zeros(3))
    simulate_segments(system, rpm(5000), 1e-3, [Segment(10, modes()) for _ in range(4)], heat=heat)
    rise = lumped.temperature[-1] - system.cut.temperature
    # the record's last sample lies within one step of the end of the run
    assert sum(heat.energies) == pytest.approx(2.0 * rise, rel=2e-3)
    assert heat.durations == pytest.approx([10 * 2 * np.pi / rpm(5000)] * 4)


def test_a_workpiece_offset_moves_the_machined_wall_and_nothing_else():
    # a rigid cut: a constant quasi-static workpiece displacement d (towards +y) from the start
    # is the part standing d further: the forces after the first revolutions are the same, the
    # recorded workpiece displacement is d, and the finished wall lies d further (less material
    # left on the y = -R wall of down milling)
    system = benchmark_system()
    d = 5e-6
    plain = simulate_segments(system, rpm(5000), 1e-3, [Segment(20, modes()), Segment(20, modes())])
    heat = _FixedHeat(system.cut.temperature, [0.0, d, 0.0])
    moved = simulate_segments(system, rpm(5000), 1e-3, [Segment(20, modes()), Segment(20, modes())], heat=heat)
    a, b = plain.result, moved.result
    late = a.time > 0.5 * a.time[-1]
    # (1e-6 of the peak measured: the entry transient's trace in the surface memory)
    assert np.allclose(a.force_true[late], b.force_true[late], rtol=0, atol=1e-5 * np.abs(a.force_true).max())
    assert np.allclose(b.workpiece_displacement[:, 1], d)
    wa, wb = a.surface.walls[0], b.surface.walls[0]
    assert wa.name == wb.name == "y_minus"
    shift = wb.deviation - wa.deviation
    assert np.mean(shift) == pytest.approx(-d, rel=0.01)
    assert np.allclose(shift, -d, atol=0.05 * d)


def _heated(**thermal) -> dict:
    req = _request(revolutions=80)
    req["thermal"] = {"heat_fraction": 0.3, **thermal}
    req["record"] = ["Fx_N", "Fy_N", "temperature_degc", "workpiece_y_m"]
    req["toolpath"]["workpiece"]["material"]["expansion_coefficient_per_k"] = 2.3e-5
    return req


def test_heat_field_along_the_pass_sets_the_recorded_edge_temperature():
    res = solve_simulation(spec.SimulationRequest.model_validate(_heated(expansion=True)))
    segs = res.path_segments
    edge = [s.edge_temperature_degc for s in segs]
    assert edge[0] == 25.0 and all(b > 25.0 for b in edge[1:])
    # the recorded temperature is the stretch's edge temperature, held over the stretch
    temp = np.asarray(res.signals["temperature_degc"])
    t = np.arange(temp.size) / res.sample_rate_hz
    for s in segs:
        inside = (t > s.start_time_s + 1e-4) & (t < s.end_time_s - 1e-4)
        assert np.allclose(temp[inside], s.edge_temperature_degc)
    assert segs[0].thermal_displacement_um == [0.0, 0.0, 0.0]
    assert 0.01 < abs(segs[-1].thermal_displacement_um[1]) < 50.0


@pytest.mark.parametrize("thermal, changes, field", [
    ({"expansion": True}, {"toolpath.workpiece.material.expansion_coefficient_per_k": None},
     "toolpath.workpiece.material.expansion_coefficient_per_k"),
    ({"expansion": True, "heat_capacity_j_per_k": 5.0, "conductance_w_per_k": 0.1}, {}, "thermal.expansion"),
])
def test_bad_heat_requests_name_the_field(thermal, changes, field):
    req = _heated(**thermal)
    for path, value in changes.items():
        node = req
        keys = path.split(".")
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value
    with pytest.raises(ValidationError) as err:
        spec.SimulationRequest.model_validate(req)
    assert field in str(err.value)


def test_expansion_needs_a_pass():
    req = _heated(expansion=True)
    del req["toolpath"]
    req["system"]["workpiece"] = {"modes": [{"frequency_hz": 1000.0, "damping_ratio": 0.02,
                                             "stiffness_n_per_m": 1e7, "direction": "y"}]}
    req["thermal"].update(heat_capacity_j_per_k=5.0, conductance_w_per_k=0.1)
    with pytest.raises(ValidationError) as err:
        spec.SimulationRequest.model_validate(req)
    assert "thermal.expansion" in str(err.value)
