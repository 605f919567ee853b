"""The diagnosis unit's cut batches (worker/fanout.py) on a real job store: the features are the
serial run's however the batches are run, a batch whose helper stalls is run again by the unit
after its lease, a cancelled job stops the waiting unit, and with no helper alive nothing is
stored."""

from __future__ import annotations

import copy
import json
import math
import threading
import time

import numpy as np
import pytest

from solver.diagnose.likelihood import ModelState
from solver.diagnose.simulated import Simulator, State, observe_cases, simulate_task
from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign
from solver.errors import Cancelled
from worker.config import Settings
from worker.execute import Reporter
from worker.fanout import CutBatches, batch_size, diagnosis_mapper, run_batch
from worker.store import Store, request_hash

from _diagnosis_kit import SEED_CAMPAIGN

LEASE_S = 0.6


@pytest.fixture(scope="module")
def tasks():
    m = json.loads(SEED_CAMPAIGN.read_text())["model"]
    nominal = nominal_model(m["system"], m["operation"])
    cuts = grid_cuts([16200.0, 19400.0], [0.5, 1.0, 2.5], "block", prefix="b")
    data = simulated_campaign(nominal, ModelState(copy.deepcopy(m["system"])), cuts, {"block": {}}, revolutions=20)
    cases, forced = observe_cases(data, [])
    sim = Simulator(cases, data.campaign.model.system.tool.flutes, forced)
    state = State(data.campaign.model.system.model_dump(mode="json"))
    out = [sim.task(state, i) for i in range(len(cases))]
    return out, [simulate_task(t) for t in out]


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "jobs.sqlite3", lease_s=LEASE_S)
    yield s
    s.close()


def _unit(store):
    job, _ = store.create_job("alice", "diagnose", "{}", ["{}"], request_hash("diagnose", {}))
    return store.claim("parent", job.id, 0)


def _same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g.mean_force, w.mean_force)
        np.testing.assert_array_equal(g.harmonics, w.harmonics)
        assert g.ratio == w.ratio and g.label == w.label


def test_the_unit_runs_the_batches_nobody_takes_and_gets_the_serial_features(store, tasks):
    todo, want = tasks
    unit = _unit(store)
    store.worker_beat("helper")  # alive, but it never claims
    added = []
    with Reporter(store, unit) as rep:
        mapper = CutBatches(store, unit.job_id, unit.claimed_by, lambda: rep(0.5), lambda j, n: added.append(n))
        got = mapper(todo)
    _same(got, want)
    assert len(added) == math.ceil(len(todo) / batch_size(len(todo), 2)) > 1  # each batch announced
    assert store.batch_rows(unit.job_id) == []  # the round's batches are gone once it is done


def test_a_batch_whose_helper_stalls_is_run_again_by_the_unit_after_its_lease(store, tasks):
    todo, want = tasks
    unit = _unit(store)
    store.worker_beat("helper")
    held = []

    def stalled_helper():  # claims the first batch it sees, then neither renews nor finishes it
        while not held:
            b = store.claim_batch("helper")
            if b is not None:
                held.append(b)
            time.sleep(0.001)

    t = threading.Thread(target=stalled_helper, daemon=True)
    with Reporter(store, unit) as rep:
        mapper = CutBatches(store, unit.job_id, unit.claimed_by, lambda: rep(0.5),
                            lambda j, n: None if t.is_alive() or held else t.start())
        t0 = time.monotonic()
        got = mapper(todo)
    _same(got, want)
    assert held and time.monotonic() - t0 >= LEASE_S
    # the helper, waking up, finds its batch taken over: its late result is not stored
    assert not store.renew_batch(held[0])


def test_a_helper_runs_a_batch_to_the_serial_features(store, tasks):
    todo, want = tasks
    unit = _unit(store)
    store.worker_beat("helper")
    results = {}

    def helper(job_id, n):
        b = store.claim_batch("helper", job_id, n)
        assert run_batch(store, b)
        results.update(store.batch_results(job_id, [n]))

    with Reporter(store, unit) as rep:
        got = CutBatches(store, unit.job_id, unit.claimed_by, lambda: rep(0.5), helper)(todo)
    _same(got, want)
    assert len(results) == math.ceil(len(todo) / batch_size(len(todo), 2))  # every one, as announced


def test_a_cancelled_job_stops_the_unit_waiting_for_a_helper(store, tasks):
    todo, _ = tasks
    unit = _unit(store)
    store.worker_beat("helper")
    alive = threading.Event()

    def slow_helper():  # holds one batch, renewing its lease, and never finishes it
        b = None
        while b is None:
            b = store.claim_batch("helper")
        alive.set()
        while store.renew_batch(b):
            time.sleep(LEASE_S / 4)

    def announce(job_id, n):
        if not alive.is_set() and n == min(r["id"] for r in store.batch_rows(job_id)):
            threading.Thread(target=slow_helper, daemon=True).start()
            alive.wait(5)

    threading.Timer(1.0, store.cancel_job, args=(unit.job_id,)).start()
    with Reporter(store, unit) as rep:
        mapper = CutBatches(store, unit.job_id, unit.claimed_by, lambda: rep(0.5), announce)
        with pytest.raises(Cancelled):
            mapper(todo)
    assert store.job_state(unit.job_id) == "cancelled" and store.batch_rows(unit.job_id) == []


def test_with_no_helper_alive_the_unit_simulates_alone_and_stores_nothing(store, tasks):
    todo, want = tasks
    unit = _unit(store)
    with Reporter(store, unit) as rep:
        mapper, _ = diagnosis_mapper(rep, Settings(diagnosis_fanout=True))
        got = mapper(todo)
    _same(got, want)
    assert store.add_batches(unit.job_id, ["{}"]) == [1]  # the first batch ever stored


def test_the_setting_turns_the_fanout_off():
    assert diagnosis_mapper(object(), Settings(diagnosis_fanout=False))[0] is None
    assert Settings().diagnosis_fanout is True
