"""Identification charts asserted on their trace data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.charts.identify import coefficient_figure, frf_figure, stability_chart
from solver.identify.report import solve_identification
from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.io import read_campaign
from solver.model import ModalSet

REPO = Path(__file__).resolve().parents[3]


def test_seed_paper_labels_show_on_the_stability_chart():
    data = read_campaign(REPO / "tests" / "data" / "seed-paper-stability")
    fig = stability_chart(data)
    n = {t.name: len(t.x) for t in fig.data}
    # label-only cuts keep their recorded labels, one trace per label and temperature
    assert sum(n.values()) == 104
    assert n["chatter at 25 degC"] + n["chatter at 100 degC"] == 22
    t = next(t for t in fig.data if t.name == "chatter at 25 degC")
    assert t.marker.symbol == "x"
    assert (15800, 2.0) in set(zip(t.x, t.y))  # 15800 rpm: 1.5 mm stable, 2.0 mm chatter (paper)


def test_frf_and_coefficient_figures_carry_measured_and_fitted_data():
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = (SyntheticCut("a", 16200, 1.0, 0.1), SyntheticCut("b", 16200, 1.0, 0.2))
    data = make_campaign(SyntheticTruth(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]),
                                        cuts=cuts, frf_pairs=(("x", "x"),), revolutions=20))
    rep = solve_identification(data)
    fig = frf_figure(rep, data)
    measured = next(t for t in fig.data if t.name == "tcp_xx (xx) measured")
    fitted = next(t for t in fig.data if t.name == "tcp_xx (xx) fitted")
    k = int(np.argmax(measured.y))
    # the fitted peak matches the measured one within the 1 % noise level of the synthetic FRF
    assert abs(fitted.y[k] - measured.y[k]) / measured.y[k] < 0.05
    cf = coefficient_figure(rep)
    assert {t.name for t in cf.data} >= {"Fx measured", "Fx fitted", "Fy measured", "Fy fitted"}
