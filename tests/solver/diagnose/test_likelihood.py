"""The likelihood, the information criterion and the locating tests against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from solver.diagnose.likelihood import (
    FORCE_FLOOR,
    FREQ_CAP,
    Data,
    Prediction,
    force_nrmse,
    label_accuracy,
    negative_log_likelihood,
)
from solver.diagnose.locate import id_span
from solver.diagnose.select import bic, folds


def _data(depth, y, freq=None, force=None, tooth=None):
    n = len(depth)
    return Data(depth=np.asarray(depth, float), y=np.asarray(y, int),
                freq=np.full(n, np.nan) if freq is None else np.asarray(freq, float),
                force=np.full((n, 3), np.nan) if force is None else np.asarray(force, float),
                tooth=np.full(n, 300.0) if tooth is None else np.asarray(tooth, float))


def _pred(limit, freq=None, force=None):
    n = len(limit)
    return Prediction(limit=np.asarray(limit, float),
                      chatter_freq=np.full(n, np.nan) if freq is None else np.asarray(freq, float),
                      mean_force=np.zeros((n, 3)) if force is None else np.asarray(force, float))


def test_label_term_is_a_coin_toss_at_the_limit_and_logistic_off_it():
    data = _data([1e-3, 1e-3], [1, 0])
    fit = negative_log_likelihood(_pred([1e-3, 1e-3]), data, margin=0.1)
    assert fit.nll == pytest.approx(2 * math.log(2))
    # one margin beyond the limit: P(chatter) = 1 / (1 + e^-1)
    a = 1e-3 * math.exp(0.1)
    fit = negative_log_likelihood(_pred([1e-3, 1e-3]), _data([a, a], [1, 0]), margin=0.1)
    assert fit.per_cut[0] == pytest.approx(math.log(1 + math.exp(-1)))
    assert fit.per_cut[1] == pytest.approx(math.log(1 + math.exp(1)))
    assert fit.observations == 2


def test_unknown_labels_and_masked_cuts_do_not_count():
    data = _data([1e-3, 2e-3, 3e-3], [1, -1, 0])
    fit = negative_log_likelihood(_pred([1e-3] * 3), data, mask=np.array([True, True, False]))
    assert fit.nll == pytest.approx(math.log(2)) and fit.observations == 1


def test_frequency_term_allows_one_tooth_harmonic_and_is_capped():
    pred = _pred([1e-3] * 3, freq=[400.0, 400.0, 400.0])
    data = _data([1e-3] * 3, [-1] * 3, freq=[400.0, 700.0, 2000.0], tooth=[300.0] * 3)
    fit = negative_log_likelihood(pred, data)
    assert fit.per_cut[0] == pytest.approx(0.0)
    assert fit.per_cut[1] == pytest.approx(0.0)  # 700 Hz is the family member 400 + 300 Hz
    assert fit.per_cut[2] == pytest.approx(0.5 * FREQ_CAP**2)


def test_force_term_is_gaussian_with_a_floor():
    force = np.array([[100.0, 50.0, 0.0], [120.0, 60.0, 0.0]])
    data = _data([1e-3] * 2, [-1] * 2, force=force)
    exact = negative_log_likelihood(_pred([1e-3] * 2, force=force), data)
    rms = math.sqrt(np.mean(force[:, :2] ** 2))
    assert exact.sigma == pytest.approx(FORCE_FLOOR * rms)
    off = force.copy()
    off[:, :2] += 3.0
    fit = negative_log_likelihood(_pred([1e-3] * 2, force=off), data)
    assert fit.sigma == pytest.approx(3.0)
    assert fit.nll == pytest.approx(4 * 0.5 * (1 + math.log(2 * math.pi * 9.0)))
    assert force_nrmse(_pred([1e-3] * 2, force=off), data) == pytest.approx(3.0 / rms)


def test_label_accuracy_counts_the_limit_as_chatter():
    data = _data([1e-3, 2e-3, 3e-3, 1e-3], [0, 0, 1, -1])  # the cut at the limit is chatter
    assert label_accuracy(_pred([2e-3] * 4), data) == pytest.approx(2 / 3)
    assert label_accuracy(_pred([2e-3] * 2), _data([1e-3, 1e-3], [-1, -1])) is None


def test_bic_and_folds():
    assert bic(10.0, 2, 100) == pytest.approx(20.0 + 2 * math.log(100))
    data = _data([1e-3] * 10, [0, 1, 0, 1, 0, 1, -1, -1, 0, 1])
    masks = folds(data, k=4)
    total = np.sum(masks, axis=0)
    assert np.all(total[data.y >= 0] == 1) and np.all(total[data.y < 0] == 0)


def test_id_span():
    assert id_span(["c1", "c2"]) == "c1, c2"
    assert id_span([f"c{i:03d}" for i in range(31, 37)]) == "c031-c036 (6 cuts)"
