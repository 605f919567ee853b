"""The atlas chart: its colour bar beside the panels, not on one of them."""

from solver.atlas.spec import AtlasResult

from app.charts.atlas import atlas_figure


def _result() -> AtlasResult:
    speeds = [8000.0, 12000.0]
    stations = [{"pass": 0, "index": k, "position_mm": [10.0 * k, 0.0, 0.0], "planned_depth_mm": 2.0,
                 "removed_volume_mm3": 0.0, "wall_thickness_mm": 5.0 - k,
                 "workpiece_modes": [], "machine_modes": [], "stable_at_planned_depth": [False, True],
                 "lobes": {"method": "zoa", "elapsed_s": 0.1, "boundary": [
                     {"spindle_speed_rpm": n, "axial_depth_limit_mm": a, "chatter_frequency_hz": 900.0,
                      "bifurcation": "hopf"} for n, a in zip(speeds, (1.0 + k, 3.0))]}}
                for k in range(2)]
    return AtlasResult.model_validate({"stations": stations, "passes": [{"pass": 0, "best_speed_rpm": 12000.0,
                                                                         "margin": 1.5}],
                                       "spindle_speed_rpm": speeds, "max_axial_depth_mm": 10.0,
                                       "elapsed_s": 0.2})


def test_the_colour_bar_sits_right_of_both_panels():
    fig = atlas_figure(_result())
    heat = next(t for t in fig.data if t.type == "heatmap")
    right_edge = max(fig.layout.xaxis.domain[1], fig.layout.xaxis2.domain[1])
    assert heat.colorbar.x >= right_edge and heat.colorbar.xanchor == "left"
    assert heat.colorbar.title.text == "limit [mm]"
