"""The simulation charts, asserted on their trace data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.charts.simulate import simulation_figures
from solver import spec
from solver.api import solve_simulation

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"


def test_figures_carry_the_result_data():
    req = spec.SimulationRequest.model_validate(
        json.loads((EXAMPLES / "simulate_seed_supple_workpiece_16400rpm.json").read_text()))
    result = solve_simulation(req)
    figs = simulation_figures(result)
    assert set(figs) == {"force", "spectrum", "chip_thickness", "surface"}
    fx = next(t for t in figs["force"].data if t.name == "Fx")
    full = result.signals["Fx_N"]
    stride = -(-len(full) // 20_000)  # the chart thins long recordings to 20000 points
    np.testing.assert_allclose(fx.y, full[::stride])
    spec_traces = {t.name: t for t in figs["spectrum"].data}
    chatter = spec_traces["chatter peaks"]
    tooth = spec_traces["tooth harmonics"]
    # tooth harmonics sit on multiples of the tooth frequency; the top chatter peak is the 408 Hz mode
    k = np.asarray(tooth.x) / result.tooth_frequency_hz
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    assert abs(chatter.x[0] - 408.0) < 20.0
    chip = figs["chip_thickness"].data[0]
    assert max(chip.y) > 0.2  # chatter: the chip grows above the feed per tooth [mm]
    heat = figs["surface"].data[0]
    assert np.asarray(heat.z).shape == (len(result.surface.z_mm), len(result.surface.x_mm))
