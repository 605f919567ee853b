"""Cut simulations in parallel give the features of the serial run, in a process pool and, inside
a job worker's daemonic process (which may have no children), in threads."""

from __future__ import annotations

import copy
import multiprocessing
from types import SimpleNamespace

import numpy as np
import pytest

from solver.diagnose.likelihood import ModelState
from solver.diagnose.simulated import Simulator, State, observe_cases
from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign

from _diagnose_kit import seed_model


@pytest.fixture(scope="module")
def campaign():
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    truth = ModelState(copy.deepcopy(m["system"]))
    cuts = grid_cuts([16200.0, 19400.0], [0.5, 1.5], "block", prefix="b")
    data = simulated_campaign(nominal, truth, cuts, {"block": {}}, revolutions=30)
    cases, forced = observe_cases(data, [])
    return data, cases, forced


def _features(campaign, workers):
    data, cases, forced = campaign
    state = State(data.campaign.model.system.model_dump(mode="json"))
    with Simulator(cases, data.campaign.model.system.tool.flutes, forced, workers) as sim:
        kind = type(sim._pool).__name__ if sim._pool is not None else None
        out = sim.run(state, range(len(cases)))
    return kind, out


def _same(a, b):
    assert set(a) == set(b)
    for i in a:
        np.testing.assert_allclose(a[i].mean_force, b[i].mean_force, rtol=1e-12)
        np.testing.assert_allclose(a[i].harmonics, b[i].harmonics, rtol=1e-12, atol=1e-12)
        assert a[i].label == b[i].label


def test_threads_inside_a_daemonic_worker_equal_the_serial_run(campaign, monkeypatch):
    _, serial = _features(campaign, 1)
    monkeypatch.setattr(multiprocessing, "current_process", lambda: SimpleNamespace(daemon=True))
    kind, threaded = _features(campaign, 2)
    assert kind == "ThreadPoolExecutor"
    _same(serial, threaded)


def test_a_process_pool_outside_a_worker(campaign):
    _, serial = _features(campaign, 1)
    kind, pooled = _features(campaign, 2)
    assert kind == "ProcessPoolExecutor"
    _same(serial, pooled)
