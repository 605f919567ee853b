"""A simulated cut runs long enough before its record: 0.15 s and at least WARMUP_TEETH tooth periods
(a recording is the end of a long cut; at low speeds 0.15 s is a few tooth periods)."""

from __future__ import annotations

import math

import pytest

from solver.diagnose import simulated
from solver.diagnose.simulated import WARMUP_S, WARMUP_TEETH, Task


def _revolutions(monkeypatch, rpm: float, flutes: int, samples: int = 10_000, fs: float = 50_000.0) -> int:
    seen = {}

    def fake(system, omega, depth, revolutions, **kw):
        seen["revolutions"] = revolutions
        raise ValueError("stop here")

    monkeypatch.setattr(simulated, "simulate_cut", fake)
    monkeypatch.setattr(simulated, "assemble_system", lambda s: s)
    monkeypatch.setattr(simulated.spec, "system_to_si", lambda s, o: s)
    monkeypatch.setattr(simulated.spec.System, "model_validate", classmethod(lambda cls, d: d))
    monkeypatch.setattr(simulated.spec.Operation, "model_validate", classmethod(lambda cls, d: d))
    task = Task({}, {}, None, rpm, 1e-3, fs, samples, (0.0, 0.0), 0, flutes, 10, False)
    assert simulated.simulate_task(task) is None  # the fake simulator refuses, as a bad model would
    return seen["revolutions"]


@pytest.mark.parametrize("rpm, flutes", [(1070.0, 2), (600.0, 4), (3000.0, 3)])
def test_a_low_speed_cut_runs_its_tooth_periods_before_the_record(monkeypatch, rpm, flutes):
    revs = _revolutions(monkeypatch, rpm, flutes)
    record = 10_000 / 50_000.0
    tooth_periods_before = (revs * 60.0 / rpm - record) * flutes * rpm / 60.0
    assert tooth_periods_before >= WARMUP_TEETH
    assert tooth_periods_before < WARMUP_TEETH + flutes  # whole revolutions, no more


def test_a_high_speed_cut_runs_the_warm_up_time(monkeypatch):
    rpm, flutes = 18_000.0, 2
    revs = _revolutions(monkeypatch, rpm, flutes)
    assert revs == math.ceil((0.2 + WARMUP_S) * rpm / 60.0)
    assert WARMUP_S * flutes * rpm / 60.0 > WARMUP_TEETH
