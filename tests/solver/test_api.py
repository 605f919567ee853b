"""The wire entry points of lobe and simulation jobs: what they tell the caller about the accuracy of a
boundary, and the cut named as requested."""

import json
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.api import solve_lobes
from solver.stability import MIN_STEPS_PER_VIBRATION, LobeOptions, compute_lobes

EXAMPLE = Path(__file__).resolve().parents[2] / "app" / "examples" / "lobes_benchmark.json"


def _request(start, stop, count, discretization=40, method="sdm"):
    d = json.loads(EXAMPLE.read_text())
    d["spindle_speed_rpm"] = {"start": start, "stop": stop, "count": count}
    d["discretization"] = discretization
    d["method"] = method
    return spec.LobeRequest.model_validate(d)


def test_coarse_steps_at_low_speed_are_reported_with_the_discretization_that_resolves_them():
    result = solve_lobes(_request(1500, 1500, 1))
    assert len(result.warnings) == 1
    text = result.warnings[0]
    assert "discretization 40" in text and "1500 rpm" in text
    needed = int(text.rsplit("discretization ", 1)[1].split()[0])
    # at 1500 rpm the 922 Hz chatter makes ~18 periods per tooth pass: 10 steps each
    assert 150 <= needed <= 250
    # the warning is earned: at m = 40 the limit is far above the converged one; at the suggested
    # discretization it is within 5 % (second-order error at 10 steps per vibration period)
    req = _request(1500, 1500, 1)
    system = spec.system_to_si(req.system, req.operation)
    omega = np.array([1500.0]) * 2 * np.pi / 60
    coarse = result.boundary[0].axial_depth_limit_mm * 1e-3
    fine = compute_lobes(system, omega, 0.02, "sdm", LobeOptions(discretization=640)).depth_limit[0]
    suggested = compute_lobes(system, omega, 0.02, "sdm", LobeOptions(discretization=needed)).depth_limit[0]
    assert coarse / fine > 1.3
    assert suggested / fine == pytest.approx(1.0, abs=0.05)
    again = solve_lobes(_request(1500, 1500, 1, discretization=needed))
    assert again.warnings == []


def test_resolved_speeds_and_frequency_domain_methods_carry_no_warning():
    # 20000 rpm, m = 40: 922 Hz x 1.5 ms = 1.4 periods per tooth pass, ~29 steps per period
    assert solve_lobes(_request(20000, 25000, 3)).warnings == []
    assert solve_lobes(_request(1500, 1500, 1, method="zoa")).warnings == []
    assert MIN_STEPS_PER_VIBRATION == 10


def test_a_simulation_names_its_cut_as_requested():
    # through SI and back, 8000 rpm reads 7999.999999999999 and 0.9 mm 0.9000000000000001
    d = json.loads(EXAMPLE.read_text())
    req = spec.SimulationRequest.model_validate({
        "system": d["system"], "operation": d["operation"], "spindle_speed_rpm": 8000,
        "axial_depth_mm": 0.9, "revolutions": 3})
    from solver.api import solve_simulation

    result = solve_simulation(req)
    assert (result.spindle_speed_rpm, result.axial_depth_mm) == (8000.0, 0.9)
    assert result.tooth_frequency_hz == pytest.approx(8000 / 60 * d["system"]["tool"]["flutes"], rel=1e-12)
