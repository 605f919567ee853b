"""The machine along a simulated pass (``toolpath.machine``): its tool-point modes evaluated at each
stretch's axis positions as the atlas evaluates them (solver.atlas.core.machine_modes_at), its
vibration carried between stretches by the tool point's motion (solver.simulate.carry_tool_state)."""

from __future__ import annotations

import copy
import dataclasses
import json

import numpy as np
import pytest
from pydantic import ValidationError

from solver import spec
from solver.api import solve_simulation
from solver.atlas.core import interpolate_positions, machine_modes_at, rotate_modes, significant_modes, wire_modes
from solver.atlas.spec import MultibodySpec
from solver.dynamics.build import assemble_system
from solver.dynamics.multibody import Body, Joint, MultibodyModel
from solver.model import ModalSet
from solver.simulate import Segment, carry_tool_state, simulate_segments
from solver.simulate.path import simulate_along_path

from _simulate_kit import EXAMPLES, benchmark_system, modes, rpm

#: app/examples/simulate_wall_pass.json shortened to three stretches of 20 revolutions
BASE = {**json.loads((EXAMPLES / "simulate_wall_pass.json").read_text(encoding="utf-8")), "revolutions": 60}


def _request(machine: dict | None = None, **toolpath) -> dict:
    req = copy.deepcopy(BASE)
    if machine is not None:
        req["toolpath"]["machine"] = machine
    req["toolpath"].update(toolpath)
    return req


def _modes_at(frequency_hz: float, direction=(1.0, 0.0, 0.0)) -> list[dict]:
    """The example's two machine modes at another frequency, the first along ``direction``."""
    x, y = BASE["system"]["machine"]["modes"]
    return [dict(x, frequency_hz=frequency_hz, direction=list(direction)), dict(y, frequency_hz=frequency_hz)]


def _measured(x0: float, x1: float, f0: float, f1: float, origin_x: float = 0.0) -> dict:
    return {"positions": [{"axes_mm": {"x": x0 + origin_x}, "modes": _modes_at(f0)},
                          {"axes_mm": {"x": x1 + origin_x}, "modes": _modes_at(f1, (0.8, 0.6, 0.0))}]}


def _same_results(a: spec.SimulationResult, b: spec.SimulationResult) -> None:
    assert a.signals == b.signals
    sa = [s.model_dump(exclude={"machine_modes"}) for s in a.path_segments]
    sb = [s.model_dump(exclude={"machine_modes"}) for s in b.path_segments]
    assert sa == sb


def test_a_machine_that_holds_everywhere_gives_the_fixed_machine_run_to_the_bit():
    plain = solve_simulation(spec.SimulationRequest.model_validate(_request()))
    fixed = {"modes": BASE["system"]["machine"]["modes"]}
    along = solve_simulation(spec.SimulationRequest.model_validate(_request(fixed)))
    _same_results(plain, along)
    assert plain.path_segments[0].machine_modes is None
    assert all(s.machine_modes == wire_modes(spec.modes_to_si(spec.Machine(**fixed).modes))
               for s in along.path_segments)


def test_a_multibody_machine_that_no_axis_moves_gives_the_fixed_machine_run_to_the_bit():
    model = MultibodyModel(
        bodies=(Body("head", 40.0, (0.4, 0.4, 0.2), (0.0, 0.0, 0.3), ()),),
        joints=(Joint("mount", None, "head", (0.0, 0.0, 0.3), (3e8, 2e8, 5e8, 4e7, 4e7, 4e7),
                      (6e3, 5e3, 8e3, 60.0, 60.0, 60.0), ()),),
    )
    mb = MultibodySpec.from_model(model, "head", (0.0, 0.0, 0.2))
    req = spec.SimulationRequest.model_validate(_request({"multibody": mb.model_dump()}, origin_mm=[50.0, 0.0, 100.0]))
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    at_home = significant_modes(rotate_modes(machine_modes_at(req.toolpath.machine, [0.0, 0.0, 0.0]), 0.0))
    assert at_home.count >= 2
    args = (rpm(req.spindle_speed_rpm), req.axial_depth_mm * 1e-3, req.revolutions, req.sample_rate_hz)
    kw = dict(ramp_revolutions=req.ramp_revolutions)
    along = simulate_along_path(req.toolpath, system, *args, **kw)
    fixed = simulate_along_path(req.toolpath.model_copy(update={"machine": None}),
                                dataclasses.replace(system, machine=at_home), *args, **kw)
    assert all(st.machine is not None and st.machine.count == at_home.count for st in along.stretches)
    for f in ("force", "tool_displacement", "workpiece_displacement"):
        assert np.array_equal(getattr(along.run.result, f), getattr(fixed.run.result, f)), f
    for a, b in zip(along.run.segments, fixed.run.segments):
        assert np.array_equal(np.array(dataclasses.astuple(a), float), np.array(dataclasses.astuple(b), float),
                              equal_nan=True)


@pytest.mark.parametrize("ends, rotation", [(([0, 0], [30, 0]), 0.0), (([30, 0], [0, 0]), -np.pi)])
def test_each_stretch_runs_on_the_atlas_interpolation_at_its_axis_positions(ends, rotation):
    # positions measured in the machine frame, the workpiece's origin 100 mm along x: the pass's
    # x = 0..30 mm is machine x = 100..130 mm; the modes soften from 2834 to 2000 Hz and the
    # first turns from x towards (0.8, 0.6, 0); against the feed (-x) the tool frame is turned
    # by -pi, as at an atlas station
    req = _request(_measured(-5.0, 35.0, 2834.0, 2000.0, origin_x=100.0), origin_mm=[100.0, 0.0, 0.0])
    req["toolpath"]["passes"][0].update(from_mm=ends[0], to_mm=ends[1])
    req = spec.SimulationRequest.model_validate(req)
    res = solve_simulation(req)
    segs = res.path_segments
    assert len(segs) == 3
    f = []
    for s in segs:
        at = interpolate_positions(req.toolpath.machine, s.position_mm[0] + 100.0)
        assert s.machine_modes == wire_modes(rotate_modes(at, rotation))
        f.append(s.machine_modes[0].frequency_hz)
    w = (segs[-1].position_mm[0] + 5.0) / 40.0
    assert f[-1] == pytest.approx((1 - w) * 2834.0 + w * 2000.0, rel=1e-12)
    assert np.all(np.sign(ends[1][0] - ends[0][0]) * np.diff(f) < -20.0)
    # the first mode, (0.8, 0.6, 0)-ward in the machine frame, points back along -x in the tool frame
    # of the reversed pass
    first = np.array(segs[-1].machine_modes[0].direction)
    assert first[1] * first[0] > 0.01 and np.sign(first[0]) == (1.0 if rotation == 0.0 else -1.0)


def test_an_isotropic_machine_turned_between_stretches_is_the_same_machine():
    # two equal modes along x and y and the same two turned by 30 degrees per stretch are one
    # machine: carried by the tool point's motion the run is the unturned run to rounding, while
    # keeping the modal coordinates as they are would jump the tool by the turn
    def pair(angle):
        c, s = np.cos(angle), np.sin(angle)
        return modes((922.0, 0.011, 1340049.6, (c, s, 0.0)), (922.0, 0.011, 1340049.6, (-s, c, 0.0)))

    turns = [pair(np.radians(30.0 * k)) for k in range(4)]
    system = benchmark_system(radial_ratio=0.5, machine=turns[0])
    empty = modes()
    speed, depth = rpm(5000), 5e-4
    one = simulate_segments(system, speed, depth, [Segment(10, empty) for _ in range(4)])

    def run(carry):
        segs = [Segment(10, empty, machine=turns[0])]
        segs += [Segment(10, empty, machine=new, enter_machine=(lambda q, a=old, b=new: carry(a, b, q)))
                 for old, new in zip(turns, turns[1:])]
        return simulate_segments(system, speed, depth, segs).result

    carried = run(carry_tool_state)
    kept = run(lambda old, new, q: q)
    ref = one.result.tool_displacement[:, :2]
    scale = np.abs(ref).max()
    assert scale > 1e-7  # the tool vibrates
    assert np.allclose(carried.tool_displacement[:, :2], ref, rtol=0, atol=1e-8 * scale)
    force = one.result.force_true
    assert np.allclose(carried.force_true, force, rtol=0, atol=1e-8 * np.abs(force).max())
    assert np.abs(kept.tool_displacement[:, :2] - ref).max() > 1e-3 * scale


def test_the_tool_point_motion_is_kept_through_the_mode_shapes():
    rng = np.random.default_rng(4)
    old = modes(*[(800.0 + 100 * k, 0.02, 1e7, tuple(rng.normal(size=3))) for k in range(4)])
    new = modes(*[(900.0 + 100 * k, 0.03, 2e7, tuple(rng.normal(size=3))) for k in range(4)])
    z = rng.normal(size=(4, 2)) * [1e-6, 1e-2]
    moved = carry_tool_state(old, new, z)
    assert np.allclose(new.direction.T @ moved, old.direction.T @ z, rtol=1e-12, atol=0)
    # the same modes keep the state as it is
    assert np.array_equal(carry_tool_state(old, old, z), z)
    # fewer new modes than directions: the least-squares projection onto their span
    two = ModalSet(omega_n=new.omega_n[:2], zeta=new.zeta[:2], stiffness=new.stiffness[:2],
                   direction=new.direction[:2].copy())
    q2 = carry_tool_state(old, two, z)
    best = np.linalg.lstsq(two.direction.T, old.direction.T @ z, rcond=None)[0]
    assert q2.shape == (2, 2) and np.allclose(q2, best, rtol=1e-12)


@pytest.mark.parametrize("machine, toolpath, field", [
    # the pass runs x = 0..30 mm
    (_measured(5.0, 35.0, 2834.0, 2000.0), {}, "toolpath.machine.positions: the x positions cover"),
    (_measured(-5.0, 25.0, 2834.0, 2000.0), {}, "toolpath.machine.positions: the x positions cover"),
    (_measured(-5.0, 35.0, 2834.0, 2000.0), {"origin_mm": [10.0, 0.0, 0.0]},
     "toolpath.machine.positions: the x positions cover"),
    ({"positions": [{"axes_mm": {"x": 0.0}, "modes": _modes_at(2834.0)},
                    {"axes_mm": {"y": 40.0}, "modes": _modes_at(2000.0)}]}, {},
     "positions: expected every position on the same single axis"),
    ({"modes": _modes_at(2834.0), "positions": _measured(-5.0, 35.0, 2834.0, 2000.0)["positions"]}, {},
     "machine: expected one of modes, positions or multibody"),
])
def test_bad_machines_along_the_pass_name_the_field(machine, toolpath, field):
    with pytest.raises(ValidationError) as err:
        spec.SimulationRequest.model_validate(_request(machine, **toolpath))
    assert field in str(err.value)
    assert "toolpath.machine" in str(err.value)


def test_positions_that_cover_the_pass_shifted_by_the_origin_are_accepted():
    req = spec.SimulationRequest.model_validate(
        _request(_measured(-5.0, 35.0, 2834.0, 2000.0, origin_x=10.0), origin_mm=[10.0, 0.0, 0.0]))
    assert req.toolpath.machine.axis == "x"


def test_a_measured_frf_is_refused_with_a_machine_along_the_pass():
    req = _request(_measured(-5.0, 35.0, 2834.0, 2000.0))
    freq = np.linspace(1000.0, 4000.0, 50)
    h = (1.0 / (5e8 * (1 - (freq / 2834.0) ** 2 + 0.06j * freq / 2834.0)))
    req["system"]["machine"]["frf"] = [{"excitation": "x", "response": "x", "frequency_hz": freq.tolist(),
                                        "real_m_per_n": h.real.tolist(), "imag_m_per_n": h.imag.tolist()}]
    with pytest.raises(ValidationError) as err:
        spec.SimulationRequest.model_validate(req)
    assert "system.machine.frf" in str(err.value)
