"""A cut far past its stability limit whose response diverges is a result: ``stable: false``, a
note, the record up to the divergence, finite numbers only."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from solver import spec
from solver.api import solve_lobes, solve_simulation
from solver.simulate.core import DIVERGENCE_RADII

from _simulate_kit import EXAMPLES


def diverging_request(surface_model: str = "dexel") -> spec.SimulationRequest:
    """The seed chatter example (two modes) with eight flutes in a full slot, 500 mm deep."""
    body = json.loads((EXAMPLES / "simulate_seed_chatter_17800rpm.json").read_text())
    body["system"]["tool"]["flutes"] = 8
    body["axial_depth_mm"] = 500.0
    body["revolutions"] = 40
    body["surface_model"] = surface_model
    return spec.SimulationRequest.model_validate(body)


def finite_numbers(obj) -> bool:
    if isinstance(obj, dict):
        return all(finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite_numbers(v) for v in obj)
    if isinstance(obj, float):
        return math.isfinite(obj)
    return True


def test_the_request_is_far_past_the_stability_limit():
    # precondition of the tests below, from the frequency-domain boundary (an independent method)
    req = diverging_request()
    lobes = solve_lobes(spec.LobeRequest(
        system=req.system, operation=req.operation, method="zoa", max_axial_depth_mm=100.0,
        spindle_speed_rpm={"start": req.spindle_speed_rpm, "stop": req.spindle_speed_rpm, "count": 1}))
    limit = lobes.boundary[0].axial_depth_limit_mm
    assert limit is not None and req.axial_depth_mm > 100 * limit


@pytest.mark.parametrize("surface_model", ["dexel", "angular"])
def test_diverging_cut_is_an_unstable_result_with_a_note(surface_model):
    req = diverging_request(surface_model)
    result = solve_simulation(req)
    duration = req.revolutions * 60.0 / req.spindle_speed_rpm
    assert result.stable is False
    assert result.diverged_at_s is not None and 0 < result.diverged_at_s < duration
    assert "diverged" in result.note and "tool radius" in result.note
    # the wire form holds finite numbers only (strict JSON: no NaN, no Infinity)
    text = json.dumps(json.loads(result.model_dump_json()), allow_nan=False)
    assert finite_numbers(json.loads(text))
    # the record stops at the divergence, every channel equally long, all within the bound
    n = len(result.signals["Fx_N"])
    assert {len(v) for v in result.signals.values()} == {n}
    assert n == pytest.approx(result.diverged_at_s * req.sample_rate_hz, abs=2)
    radius_m = 0.5 * req.system.tool.diameter_mm * 1e-3
    rel = np.hypot(np.subtract(result.signals["x_m"], result.signals["workpiece_x_m"]),
                   np.subtract(result.signals["y_m"], result.signals["workpiece_y_m"]))
    assert rel.max() <= DIVERGENCE_RADII * radius_m
    # it did grow: past the feed per tooth, many times its size at the entry
    assert rel.max() > req.operation.feed_per_tooth_mm * 1e-3
    assert rel[-8:].max() > 10 * rel[:8].max()
    assert result.surface is None  # no wall is given for a diverged run


def test_a_bounded_chatter_cut_is_not_marked_diverged():
    body = json.loads((EXAMPLES / "simulate_seed_chatter_17800rpm.json").read_text())
    body["revolutions"] = 40
    result = solve_simulation(spec.SimulationRequest.model_validate(body))
    assert result.stable is False  # chatter, saturated by the tool leaving the cut
    assert result.diverged_at_s is None and result.note is None
    assert result.surface is not None
