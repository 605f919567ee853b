"""The diagnosis chart, asserted on its trace data: corrected lobes, the nominal boundary and the
cuts of each condition; the hypotheses' change of BIC."""

from __future__ import annotations

import pytest

from app.charts.diagnose import boundary_figure, diagnosis_page, hypotheses_figure
from solver.diagnose import diagnose
from solver.io import read_campaign

from pathlib import Path

SEED = Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability"


@pytest.fixture(scope="module")
def report():
    return diagnose(read_campaign(SEED))


def test_boundary_figure_shows_both_boundaries_and_the_cuts(report):
    hot = next(b for b in report.boundaries if b.workpiece_temperature_degc == 100.0)
    fig = boundary_figure(report, hot)
    names = [t.name for t in fig.data]
    nominal = next(t for t in fig.data if t.name == "nominal boundary (before)")
    assert list(nominal.y) == [p.axial_depth_limit_mm for p in hot.before.boundary]
    after = next(t for t in fig.data if t.name and t.name.startswith("boundary"))
    assert list(after.y) == [p.axial_depth_limit_mm for p in hot.after.boundary]
    # softening raises the 100 degC boundary everywhere
    assert all(a > b for a, b in zip(after.y, nominal.y))
    cuts = [t for t in fig.data if t.name and t.name.startswith("cuts: ")]
    assert sum(len(t.x) for t in cuts) == len(hot.cuts) and {"cuts: stable", "cuts: chatter"} <= set(names)


def test_hypotheses_figure_and_page(report):
    fig = hypotheses_figure(report)
    assert list(fig.data[0].y) == [h.delta_bic for h in report.hypotheses]
    page = diagnosis_page(report, "seed")
    assert page.count("<div") >= len(report.boundaries) + 1 and "stable above the predicted limit" in page


def test_conditions_come_coolest_first_with_their_condition_in_the_title(report):
    from app.api.charts import diagnosis_figures

    temps = sorted({b.workpiece_temperature_degc for b in report.boundaries})
    assert len(temps) >= 2  # the seed campaign: 25 and 100 degC
    figs = diagnosis_figures(report)
    stability = [f for name, f in figs.items() if name.startswith("stability")]
    titles = [f.layout.title.text for f in stability]
    shown = [float(t.split("<sup>")[1].split(", ")[1].removesuffix(" °C")) for t in titles]
    assert shown == sorted(shown) and shown[0] == temps[0]
    # the headline and the condition on two lines: no line longer than the chart holds
    for t in titles:
        head, cond = t.split("<br>")
        assert head.startswith("Corrected (") and cond.startswith("<sup>workpiece ")
        assert len(head) <= 60 and len(cond) <= 80 + len("<sup></sup>")
