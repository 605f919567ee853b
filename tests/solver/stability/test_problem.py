"""The reduction of a milling system to a stability problem."""

import numpy as np
import pytest

from solver import spec
from solver.stability import METHODS, build_problem, compute_lobes, resolve_method
from solver.errors import InvalidInputError

SYSTEM = {
    "tool": {"diameter_mm": 8.0, "flutes": 2},
    "cutting": {"kt_n_per_mm2": 796.0, "kr_n_per_mm2": 168.0,
                "temperature_law": {"scale_c_per_degc": 0.04, "exponent_b": 0.25}},
    "machine": {"modes": [{"frequency_hz": 2834.0, "damping_ratio": 0.03, "stiffness_n_per_m": 1e7, "direction": "x"}]},
    "workpiece": {"modes": [{"frequency_hz": 408.0, "damping_ratio": 0.02, "stiffness_n_per_m": 5e6, "direction": [0.6, 0.8, 0.0]}]},
}
OPERATION = {"radial_depth_mm": 2.0, "feed_per_tooth_mm": 0.1, "milling": "up", "workpiece_temperature_degc": 100.0}


def _problem():
    return build_problem(spec.system_to_si(spec.System.model_validate(SYSTEM), spec.Operation.model_validate(OPERATION)))


def test_temperature_law_scales_coefficients_at_the_cut_temperature():
    p = _problem()
    factor = (0.04 * 100.0) ** -0.25  # seed paper eq. (9)
    assert p.K_t == pytest.approx(796e6 * factor)
    assert p.K_r == pytest.approx(168e6 * factor)


def test_workpiece_modes_add_to_the_relative_receptance():
    p = _problem()
    assert p.modes.count == 2
    w = 2 * np.pi * np.array([408.0, 2834.0])
    tool = spec.modes_to_si(spec.System.model_validate(SYSTEM).machine.modes).receptance(w)
    wp = spec.modes_to_si(spec.System.model_validate(SYSTEM).workpiece.modes).receptance(w)
    np.testing.assert_allclose(p.modes.receptance(w), tool + wp)
    # the oblique workpiece mode couples x and y
    assert abs(p.modes.receptance(w)[0, 0, 1]) > 0


def test_up_milling_immersion():
    p = _problem()
    assert p.entry == 0.0
    assert p.exit == pytest.approx(np.arccos(1 - 2 * 2.0 / 8.0))


def test_auto_method_and_unknown_method():
    p = _problem()
    assert resolve_method("auto", p) == "sdm"
    with pytest.raises(InvalidInputError, match="zoa, multifrequency, sdm, fdm, krylov, auto"):
        resolve_method("magic", p)


@pytest.mark.parametrize("method", sorted(METHODS))
@pytest.mark.parametrize(("speeds", "depth", "field"), [
    ([1000.0, -5.0], 0.01, "omega_spindle"),
    ([1000.0, float("nan")], 0.01, "omega_spindle"),
    ([], 0.01, "omega_spindle"),
    ([1000.0], float("nan"), "max_depth"),
    ([1000.0], 0.0, "max_depth"),
])
def test_every_method_checks_speeds_and_depth_alike(method, speeds, depth, field):
    # one check of the speeds and the depth, the same for every method, before its own work
    system = spec.system_to_si(spec.System.model_validate(SYSTEM), spec.Operation.model_validate(OPERATION))
    with pytest.raises(InvalidInputError) as info:
        compute_lobes(system, np.array(speeds), depth, method)
    assert info.value.field == field
    assert info.value.expected == {"omega_spindle": "a non-empty list of finite speeds > 0 [rad/s]",
                                   "max_depth": "a finite depth > 0 [m]"}[field]
