"""The lobe chart draws what the result says (asserted on trace data, not pixels)."""

from __future__ import annotations

import pytest

from app.charts.lobes import lobe_figure
from _service_kit import benchmark_lobe_request

from solver import spec
from solver.api import solve_lobes

# the reference benchmark at a/D = 0.05
REQUEST = {**benchmark_lobe_request(count=101, radial_mm=0.5), "max_axial_depth_mm": 5.0}


@pytest.fixture(scope="module")
def zoa_result():
    return solve_lobes(spec.LobeRequest.model_validate({**REQUEST, "method": "zoa"}))


@pytest.fixture(scope="module")
def mf_result():
    req = {**REQUEST, "method": "multifrequency", "spindle_speed_rpm": {"start": 14000, "stop": 22000, "count": 17}}
    return solve_lobes(spec.LobeRequest.model_validate(req))


def _trace(fig, name_start):
    found = [t for t in fig.data if t.name.startswith(name_start)]
    assert found, [t.name for t in fig.data]
    return found


def test_boundary_trace_is_the_result_boundary(zoa_result):
    fig = lobe_figure(zoa_result)
    (b,) = _trace(fig, "boundary")
    assert list(b.x) == [p.spindle_speed_rpm for p in zoa_result.boundary]
    assert list(b.y) == [p.axial_depth_limit_mm for p in zoa_result.boundary]
    assert any(p.axial_depth_limit_mm is None for p in zoa_result.boundary)  # gaps stay gaps
    assert [c[0] for c in b.customdata] == [p.chatter_frequency_hz for p in zoa_result.boundary]


def test_every_lobe_is_drawn(zoa_result):
    fig = lobe_figure(zoa_result)
    lobes = _trace(fig, "lobes")
    assert len(lobes) == len(zoa_result.lobes)
    for trace, lobe in zip(lobes, zoa_result.lobes):
        assert list(trace.x) == lobe.spindle_speed_rpm
        assert list(trace.y) == lobe.axial_depth_mm
        assert [c[0] for c in trace.customdata] == lobe.chatter_frequency_hz
        assert f"<extra>lobe {lobe.lobe_number}</extra>" in trace.hovertemplate
    # one legend entry names the grey lobes, not the number of the first one
    assert [t.showlegend for t in lobes] == [True] + [False] * (len(lobes) - 1)
    assert lobes[0].name == "lobes (one per lobe number)"


def test_speeds_without_a_limit_are_marked(zoa_result):
    fig = lobe_figure(zoa_result)
    (marks,) = _trace(fig, "stable up to the depth searched")
    free = [p.spindle_speed_rpm for p in zoa_result.boundary if p.axial_depth_limit_mm is None]
    assert free and list(marks.x) == free
    top = fig.layout.yaxis.range[1]
    assert all(0 < y <= top for y in marks.y)


def test_the_legend_is_clear_of_the_speed_axis_title(zoa_result):
    legend = lobe_figure(zoa_result).layout.legend
    assert legend.orientation == "v" and legend.x > 1 and legend.xanchor == "left"


def test_hover_text_has_speed_depth_and_frequency(zoa_result):
    fig = lobe_figure(zoa_result, cuts=[{"id": "c1", "spindle_speed_rpm": 9000, "axial_depth_mm": 1.0,
                                         "label": "stable"}])
    for t in fig.data:
        if t.name == "stable up to the depth searched":
            continue  # no depth limit there, hence no depth or frequency to give
        h = t.hovertemplate
        assert "rpm" in h and "depth" in h and "frequency" in h and "Hz" in h, t.name


def test_frequency_panel_separates_flip_from_hopf(mf_result):
    fig = lobe_figure(mf_result)
    kinds = {p.bifurcation for p in mf_result.boundary}
    assert {"flip", "hopf"} <= kinds
    for kind in ("hopf", "flip"):
        (t,) = _trace(fig, f"{kind} chatter")
        pts = [p for p in mf_result.boundary if p.bifurcation == kind]
        assert list(t.x) == [p.spindle_speed_rpm for p in pts]
        assert list(t.y) == [p.chatter_frequency_hz for p in pts]
        assert t.yaxis == "y2"  # second panel


def test_cuts_are_overlaid_by_label_and_units_convert(zoa_result):
    cuts = [
        {"id": "a", "spindle_speed_rpm": 9000, "axial_depth_mm": 1.0, "label": "stable"},
        {"id": "b", "spindle_speed_rpm": 9000, "axial_depth_mm": 3.0, "label": "chatter", "chatter_frequency_hz": 905.0},
        {"id": "c", "spindle_speed_rpm": 12000, "axial_depth_mm": 0.5, "label": "stable"},
    ]
    fig = lobe_figure(zoa_result, cuts=cuts, depth_unit="um")
    (stable,) = _trace(fig, "cuts: stable")
    (chatter,) = _trace(fig, "cuts: chatter")
    assert list(stable.x) == [9000, 12000] and list(stable.y) == [1000.0, 500.0]
    assert list(chatter.y) == [3000.0]
    (b,) = _trace(fig, "boundary")
    finite = [(y, p.axial_depth_limit_mm) for y, p in zip(b.y, zoa_result.boundary) if y is not None]
    assert all(y == pytest.approx(1e3 * d) for y, d in finite)
    assert "[um]" in fig.layout.yaxis.title.text
    with pytest.raises(ValueError, match="depth_unit"):
        lobe_figure(zoa_result, depth_unit="inch")


def test_page_is_self_contained(zoa_result):
    html = lobe_figure(zoa_result).to_html(include_plotlyjs=True, full_html=True)
    assert "<script src=\"http" not in html and "Plotly.newPlot" in html
    assert "boundary (zoa)" in html
