"""The wire models reject what system.md forbids, and say where and why."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from pydantic import ValidationError

from solver import spec

SYSTEM = {
    "tool": {"diameter_mm": 8.0, "flutes": 1, "helix_angle_deg": 0.0, "pitch_angles_deg": None,
             "runout_um": 0.0, "runout_angle_deg": 0.0},
    "cutting": {"kt_n_per_mm2": 796.0, "kr_n_per_mm2": 168.0, "ka_n_per_mm2": 0.0, "kte_n_per_mm": 0.0,
                "kre_n_per_mm": 0.0, "kae_n_per_mm": 0.0, "temperature_law": None, "process_damping": None},
    "machine": {"modes": [
        {"frequency_hz": 2834.0, "damping_ratio": 0.02, "stiffness_n_per_m": 2.0e7, "direction": "x"},
        {"frequency_hz": 2834.0, "damping_ratio": 0.02, "stiffness_n_per_m": 2.0e7, "direction": "y"},
    ], "frf": None},
    "workpiece": None,
}
REQUEST = {
    "system": SYSTEM,
    "operation": {"radial_depth_mm": 8.0, "feed_per_tooth_mm": 0.2, "milling": "down",
                  "workpiece_temperature_degc": 25.0},
    "spindle_speed_rpm": {"start": 5000, "stop": 25000, "count": 200},
    "max_axial_depth_mm": 10.0,
    "method": "sdm",
    "discretization": 40,
}


def _errors(data):
    with pytest.raises(ValidationError) as info:
        spec.LobeRequest.model_validate(data)
    return [(".".join(str(p) for p in e["loc"]), e["msg"]) for e in info.value.errors()]


def _with(path, value):
    data = copy.deepcopy(REQUEST)
    node = data
    *head, last = path
    for key in head:
        node = node[key]
    node[last] = value
    return data


def test_the_documented_example_is_valid():
    req = spec.LobeRequest.model_validate(REQUEST)
    assert req.spindle_speed_rpm.values()[[0, -1]].tolist() == [5000.0, 25000.0]
    assert req.spindle_speed_rpm.values().size == 200


@pytest.mark.parametrize("path", [
    ("colour",),
    ("system", "tool", "colour"),
    ("system", "machine", "modes", 0, "mass_kg"),
    ("operation", "spindle_rpm"),
])
def test_unknown_fields_are_rejected_at_their_path(path):
    errs = _errors(_with(path, 1.0))
    assert any(loc == ".".join(str(p) for p in path) and "Extra inputs" in msg for loc, msg in errs), errs


@pytest.mark.parametrize("path, value, fragment", [
    (("system", "machine", "modes", 0, "damping_ratio"), 1.5, "less than 1"),
    (("system", "machine", "modes", 1, "damping_ratio"), 0.0, "greater than 0"),
    (("system", "machine", "modes", 0, "frequency_hz"), -10.0, "greater than 0"),
    (("system", "machine", "modes", 0, "stiffness_n_per_m"), 0.0, "greater than 0"),
    (("system", "tool", "flutes"), 0, "greater than or equal to 1"),
    (("system", "tool", "flutes"), 33, "less than or equal to 32"),
    (("system", "tool", "diameter_mm"), math.inf, "finite"),
    (("system", "cutting", "kt_n_per_mm2"), math.nan, "finite"),
    (("operation", "milling"), "climb", "'down' or 'up'"),
    (("spindle_speed_rpm", "count"), 0, "greater than or equal to 1"),
    (("max_axial_depth_mm",), -1.0, "greater than 0"),
    (("method",), "magic", "'zoa'"),
    (("discretization",), 2, "greater than or equal to 4"),
    (("harmonics",), -1, "greater than or equal to 0"),
])
def test_out_of_range_values_name_the_field_and_the_range(path, value, fragment):
    errs = _errors(_with(path, value))
    loc = ".".join(str(p) for p in path)
    assert any(e_loc == loc and fragment in msg for e_loc, msg in errs), errs


def test_radial_depth_above_the_diameter_is_rejected_with_both_values():
    errs = _errors(_with(("operation", "radial_depth_mm"), 9.0))
    assert any("operation.radial_depth_mm" in msg and "9.0" in msg and "8.0" in msg for _, msg in errs), errs


def test_pitch_angles_must_match_the_flutes_and_sum_to_360():
    bad_count = _with(("system", "tool", "pitch_angles_deg"), [180.0, 180.0])
    assert any("pitch_angles_deg" in msg and "one per flute" in msg for _, msg in _errors(bad_count))
    four = _with(("system", "tool", "flutes"), 4)
    four["system"]["tool"]["pitch_angles_deg"] = [70.0, 110.0, 70.0, 100.0]
    assert any("summing to 350" in msg for _, msg in _errors(four))


def test_speed_range_must_increase():
    errs = _errors(_with(("spindle_speed_rpm",), {"start": 9000, "stop": 8000, "count": 5}))
    assert any(loc == "spindle_speed_rpm" and "stop" in msg for loc, msg in errs), errs


def test_mode_direction_must_be_a_unit_vector():
    errs = _errors(_with(("system", "machine", "modes", 0, "direction"), [1.0, 1.0, 0.0]))
    assert any("unit vector" in msg for _, msg in errs), errs
    ok = spec.LobeRequest.model_validate(_with(("system", "machine", "modes", 0, "direction"), [0.6, 0.8, 0.0]))
    assert ok.system.machine.modes[0].direction_vector().tolist() == pytest.approx([0.6, 0.8, 0.0])


def test_a_machine_needs_modes_or_an_frf():
    errs = _errors(_with(("system", "machine"), {"modes": [], "frf": None}))
    assert any("at least one mode or a measured frf" in msg for _, msg in errs), errs


def test_measured_frf_lengths_and_order_are_checked():
    frf = {"excitation": "x", "response": "x", "frequency_hz": [10.0, 20.0, 30.0],
           "real_m_per_n": [1e-7, 2e-7], "imag_m_per_n": [0.0, 0.0, 0.0]}
    errs = _errors(_with(("system", "machine", "frf"), [frf]))
    assert any("one per frequency" in msg for _, msg in errs), errs
    frf = {**frf, "frequency_hz": [10.0, 30.0, 20.0], "real_m_per_n": [1e-7, 2e-7, 3e-7]}
    assert any("strictly increasing" in msg for _, msg in _errors(_with(("system", "machine", "frf"), [frf])))


def test_conversion_to_si_happens_once_and_exactly():
    req = spec.LobeRequest.model_validate(REQUEST)
    si = spec.system_to_si(req.system, req.operation)
    assert si.tool.diameter == pytest.approx(8e-3)
    assert si.law.K_t == pytest.approx(796e6) and si.law.K_r == pytest.approx(168e6)
    assert si.machine.omega_n[0] == pytest.approx(2 * np.pi * 2834.0)
    assert si.cut.radial_depth == pytest.approx(8e-3) and si.cut.feed_per_tooth == pytest.approx(2e-4)
    assert si.tool.pitch.tolist() == pytest.approx([2 * np.pi])
    # a slot in down milling: entry 0, exit pi (Altintas)
    entry, exit_ = si.cut.immersion_angles(si.tool.diameter)
    assert entry == pytest.approx(0.0, abs=1e-12) and exit_ == pytest.approx(np.pi)


def test_lobe_result_round_trips_without_nan():
    from solver.results import StabilityLobes

    lobes = StabilityLobes(
        method="zoa", omega_spindle=np.array([1000.0, 2000.0]), depth_limit=np.array([1e-3, np.nan]),
        chatter_freq=np.array([900.0, np.nan]), bifurcation=("hopf", ""), elapsed=0.01,
    )
    wire = spec.lobe_result_from(lobes)
    again = spec.LobeResult.model_validate_json(wire.model_dump_json())
    assert again.boundary[0].axial_depth_limit_mm == pytest.approx(1.0)
    assert again.boundary[1].axial_depth_limit_mm is None and again.boundary[1].bifurcation is None


# ------------------------------------------------------------------- booleans are not numbers
def _set(data, path, value):
    node = data
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value
    return data


@pytest.mark.parametrize("path", [
    ("max_axial_depth_mm",),                                    # a bounded float
    ("discretization",),                                        # a bounded int
    ("order",),                                                 # the literal 1 or 2
    ("spindle_speed_rpm", "count"),
    ("system", "tool", "flutes"),
    ("system", "tool", "runout_angle_deg"),                     # a finite float
    ("system", "machine", "modes", 0, "frequency_hz"),
    ("operation", "radial_depth_mm"),
])
@pytest.mark.parametrize("value", [True, False])
def test_a_boolean_is_refused_where_a_number_is_expected(path, value):
    data = _set(copy.deepcopy(REQUEST), path, value)
    field = ".".join(str(p) for p in path)
    assert _errors(data) == [(field, "Input should be a number, not a boolean")]
    # the same from JSON text, as the worker and the API read it
    with pytest.raises(ValidationError) as info:
        spec.LobeRequest.model_validate_json(json.dumps(data))
    assert [".".join(str(p) for p in e["loc"]) for e in info.value.errors()] == [field]


def test_a_boolean_in_a_list_of_numbers_is_refused_at_its_index():
    data = copy.deepcopy(REQUEST)
    data["system"]["tool"].update(flutes=2, pitch_angles_deg=[180.0, True])
    data["system"]["machine"]["modes"][0]["direction"] = [1.0, False, 0.0]
    fields = {f for f, _ in _errors(data)}
    assert "system.tool.pitch_angles_deg.1" in fields
    assert any(f.startswith("system.machine.modes.0.direction") and f.endswith(".1") for f in fields)


def test_integers_still_pass_for_floats_and_the_simulation_seed_refuses_a_boolean():
    data = _set(copy.deepcopy(REQUEST), ("max_axial_depth_mm",), 5)
    assert spec.LobeRequest.model_validate(data).max_axial_depth_mm == 5.0
    sim = {"system": SYSTEM, "operation": REQUEST["operation"], "spindle_speed_rpm": 8000,
           "axial_depth_mm": 1, "sensor": {"seed": True}}
    with pytest.raises(ValidationError) as info:
        spec.SimulationRequest.model_validate(sim)
    assert [e["loc"] for e in info.value.errors()] == [("sensor", "seed")]
