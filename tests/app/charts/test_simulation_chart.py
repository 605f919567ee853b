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


def _stable_result(revolutions: int):
    req = json.loads((EXAMPLES / "simulate_seed_stable_16400rpm.json").read_text())
    req["revolutions"] = revolutions
    return solve_simulation(spec.SimulationRequest.model_validate(req))


def test_machined_walls_are_one_labelled_panel_each_on_one_colour_bar():
    result = _stable_result(20)
    fig = simulation_figures(result)["surface"]
    walls = result.surface.walls
    assert len(walls) == 2
    heat = [t for t in fig.data if t.type == "heatmap"]
    assert [t.name for t in heat] == [f"{w.name} wall" for w in walls]
    # each wall in its own panel, titled with its name
    assert {t.yaxis for t in heat} == {"y", "y2"}
    assert [a.text for a in fig.layout.annotations] == [f"{w.name} wall" for w in walls]
    # one colour bar, in µm, symmetric about zero and covering every wall's values
    assert all(t.coloraxis == "coloraxis" for t in heat)
    assert fig.layout.coloraxis.colorbar.title.text == "deviation [µm]"
    peak = max(abs(v) for w in walls for row in w.deviation_um for v in row)
    assert fig.layout.coloraxis.cmin == -peak and fig.layout.coloraxis.cmax == peak
    for t, w in zip(heat, walls):
        assert np.asarray(t.z).tolist() == w.deviation_um


def test_a_long_force_record_opens_on_its_last_revolutions_with_a_slider():
    result = _stable_result(40)
    fig = simulation_figures(result)["force"]
    assert fig.layout.xaxis.rangeslider.visible
    duration_ms = len(result.signals["Fx_N"]) / result.sample_rate_hz * 1e3
    lo, hi = fig.layout.xaxis.range
    rev_ms = 60e3 / result.spindle_speed_rpm
    assert hi == duration_ms and abs((hi - lo) - 5 * rev_ms) < 1e-9
    assert "last 5 revolutions" in fig.layout.title.text
    # every sample (thinned as before) is still in the figure, for the slider
    fx = next(t for t in fig.data if t.name == "Fx")
    assert len(fx.y) == len(result.signals["Fx_N"][::-(-len(result.signals["Fx_N"]) // 20_000)])


def _segment(k: int, chatter: bool, edge: float | None) -> dict:
    return {"start_revolution": 20 * k, "end_revolution": 20 * k + 20, "start_time_s": 0.05 * k,
            "end_time_s": 0.05 * k + 0.05, "position_mm": [2.0 * k + 1, 0.0, 0.0], "removal_front_x_mm": 0.0,
            "removed_volume_mm3": 0.0, "wall_thickness_mm": 2.5,
            "workpiece_modes": [{"frequency_hz": 4000.0 + k, "damping_ratio": 0.02, "stiffness_n_per_m": 5e6,
                                 "direction": "y"}],
            "sims_ratio": 0.3 if chatter else 0.03, "chatter": chatter, "force_chatter_frequency_hz": None,
            "vibration_rms_um": 1.0, "edge_temperature_degc": edge,
            "thermal_displacement_um": None if edge is None else [0.0, 0.1 * k, 0.0]}


def test_path_charts_carry_the_segments():
    base = {"stable": False, "chatter_frequency_hz": None, "sample_rate_hz": 1000.0, "signals": {},
            "elapsed_s": 0.0, "indicators": {"sims_ratio": 0.3, "once_per_tooth_growth": 1.0,
                                             "once_per_tooth_multiplier": 1.0}}
    plain = spec.SimulationResult.model_validate(
        {**base, "path_segments": [_segment(k, k >= 2, None) for k in range(4)]})
    figs = simulation_figures(plain)
    assert "path" in figs and "path_heat" not in figs
    ratio = next(t for t in figs["path"].data if t.name == "force ratio")
    assert list(ratio.x) == [1.0, 3.0, 5.0, 7.0] and list(ratio.y) == [0.03, 0.03, 0.3, 0.3]
    first = next(t for t in figs["path"].data if t.name == "wall's first mode")
    assert list(first.y) == [4000.0, 4001.0, 4002.0, 4003.0]
    heated = spec.SimulationResult.model_validate(
        {**base, "path_segments": [_segment(k, False, 25.0 + k) for k in range(3)]})
    heat = simulation_figures(heated)["path_heat"]
    assert list(heat.data[0].y) == [25.0, 26.0, 27.0]
    assert list(heat.data[1].y) == [0.0, 0.1, 0.2]
