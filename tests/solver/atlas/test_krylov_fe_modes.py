"""krylov on a finite-element workpiece with many modes, against the dense time-domain methods on
the same modes: fdm (first order, the same discrete map: equal to solver tolerance) and sdm (an
independent discretization)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver import spec
from solver.dynamics.build import assemble_system
from solver.api import solve_lobes

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "lobes_seed_t_bar_60mm.json"


def _request(method: str, modes_kept: int) -> spec.LobeRequest:
    data = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    data["system"]["workpiece"]["geometry"]["bar_height_mm"] = 140
    data["system"]["workpiece"]["modes_kept"] = modes_kept
    # three speeds in the workpiece lobe of the 140 mm bar (chatter near its 410 Hz mode)
    data["spindle_speed_rpm"] = {"start": 16000, "stop": 17000, "count": 3}
    data["method"] = method
    data["discretization"] = 20
    data.pop("spectral_map_depths", None)
    return spec.LobeRequest.model_validate(data)


def _limits(result) -> np.ndarray:
    return np.array([b.axial_depth_limit_mm for b in result.boundary], dtype=float)


def test_krylov_on_fifty_fe_modes_matches_fdm_and_sdm():
    req = _request("krylov", 50)
    system = assemble_system(spec.system_to_si(req.system, req.operation))
    assert system.workpiece.count >= 45  # nearly all of the 50 modes move the cut point
    krylov = _limits(solve_lobes(_request("krylov", 50)))
    fdm = _limits(solve_lobes(_request("fdm", 50)))
    sdm = _limits(solve_lobes(_request("sdm", 50)))
    assert np.all(np.isfinite(krylov))
    np.testing.assert_allclose(krylov, fdm, rtol=1e-4)
    np.testing.assert_allclose(krylov, sdm, rtol=0.10)


def test_krylov_with_hundreds_of_modes_converges_in_the_mode_count():
    # the limit of the workpiece lobe, set by the bar's lowest modes, changes little past 100
    few, many = (_limits(solve_lobes(_request("krylov", n))) for n in (100, 300))
    req = _request("krylov", 300)
    assert assemble_system(spec.system_to_si(req.system, req.operation)).workpiece.count > 250
    np.testing.assert_allclose(many, few, rtol=0.02)
