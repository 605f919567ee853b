"""Cut simulations travel as JSON: a task and its features round-trip exactly, a round-tripped
task simulates to the features of the original, and a mapper given to the simulator replaces its
pool with the same results."""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from solver.diagnose.features import CutFeatures
from solver.diagnose.likelihood import ModelState
from solver.diagnose.simulated import (
    Simulator,
    State,
    features_from_json,
    features_to_json,
    observe_cases,
    simulate_task,
    task_from_json,
    task_to_json,
)
from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign

from _diagnose_kit import seed_model


@pytest.fixture(scope="module")
def campaign():
    m = seed_model()
    nominal = nominal_model(m["system"], m["operation"])
    cuts = grid_cuts([16200.0, 19400.0], [0.5, 2.5], "block", prefix="b")
    data = simulated_campaign(nominal, ModelState(copy.deepcopy(m["system"])), cuts, {"block": {}}, revolutions=30)
    cases, forced = observe_cases(data, [])
    return data, cases, forced


def _wire(doc):
    # through JSON text as a store keeps it; NaN would not be valid JSON
    return json.loads(json.dumps(doc, allow_nan=False))


def _same(a: CutFeatures | None, b: CutFeatures | None) -> None:
    assert (a is None) == (b is None)
    if a is None:
        return
    for name in ("ratio", "chatter_freq", "peak_freq"):
        x, y = getattr(a, name), getattr(b, name)
        assert (math.isnan(x) and math.isnan(y)) or x == y, name
    assert a.chatter == b.chatter and a.revolutions == b.revolutions
    for name in ("mean_force", "harmonics", "noise"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype == np.float64, name
        np.testing.assert_array_equal(x, y)


def test_features_round_trip_exactly_with_nan_infinity_and_none():
    f = CutFeatures(ratio=math.inf, chatter=False, chatter_freq=math.nan, peak_freq=1234.5678901234567,
                    mean_force=np.array([-12.3456789012345, 0.1]), harmonics=np.array([[1.0, math.nan], [-math.inf, 2.0]]),
                    noise=np.array([0.3, math.nan]), revolutions=7)
    _same(features_from_json(_wire(features_to_json(f))), f)
    empty = CutFeatures(0.0, False, math.nan, math.nan, np.zeros(2), np.zeros((2, 0)), np.zeros(2), 1)
    _same(features_from_json(_wire(features_to_json(empty))), empty)
    assert features_to_json(None) is None and features_from_json(None) is None


def test_a_round_tripped_task_simulates_to_identical_features(campaign):
    data, cases, forced = campaign
    state = State(data.campaign.model.system.model_dump(mode="json"))
    sim = Simulator(cases, data.campaign.model.system.tool.flutes, forced)
    kinds = set()
    for i in range(len(cases)):
        task = sim.task(state, i)
        back = task_from_json(_wire(task_to_json(task)))
        assert back == task and repr(back) == repr(task)  # the simulator's cache key too
        want, got = simulate_task(task), simulate_task(back)
        _same(features_from_json(_wire(features_to_json(want))), want)
        _same(got, want)
        kinds.add(want.label)
    assert kinds == {"stable", "chatter"}  # both kinds of cut went through


def test_a_mapper_replaces_the_pool_and_gives_the_serial_features(campaign):
    data, cases, forced = campaign
    state = State(data.campaign.model.system.model_dump(mode="json"))
    flutes = data.campaign.model.system.tool.flutes
    calls = []

    def mapper(tasks):
        calls.append(len(tasks))
        return [features_from_json(_wire(features_to_json(simulate_task(task_from_json(_wire(task_to_json(t)))))))
                for t in tasks]

    with Simulator(cases, flutes, forced, 1) as serial:
        want = serial.run(state, range(len(cases)))
    with Simulator(cases, flutes, forced, 2, mapper=mapper) as mapped:
        assert mapped._pool is None
        got = mapped.run(state, range(len(cases)))
        assert mapped.run(state, range(len(cases))).keys() == got.keys()  # cached: not mapped again
    assert calls == [len(cases)]
    for i in want:
        _same(got[i], want[i])
