"""What the process-damping hypothesis says of the cuts it is fitted to."""

from types import SimpleNamespace

import pytest

from solver.diagnose import hypotheses as H
from solver.diagnose.simulated import State


@pytest.fixture
def searched(monkeypatch):
    """process_damping with its simulated search replaced: the notes it writes and the cuts it steers by."""
    seen = {}

    def grid_search(ctx, effect, states, steer, affected, n_params, seed, refine, rounds):
        seen["steer"] = steer
        return None

    monkeypatch.setattr(H, "grid_search", grid_search)
    monkeypatch.setattr(H, "informative", lambda ctx, pool, limit: list(pool))

    def run(labels):
        cases = [SimpleNamespace(rpm=rpm, label=label) for rpm, label in labels]
        notes = []
        H.process_damping(SimpleNamespace(cases=cases, base=State({"cutting": {}})), notes)
        return notes, seen.get("steer")

    return run


def test_a_low_speed_band_without_chatter_bounds_c_from_below_only(searched):
    notes, steer = searched([(800.0, "stable"), (800.0, "stable"), (18000.0, "chatter"), (18000.0, "stable")])
    assert steer == [0, 1]
    assert any("bound C from below only" in n for n in notes), notes


def test_chatter_in_the_low_speed_band_fixes_c_without_that_note(searched):
    notes, _ = searched([(800.0, "stable"), (800.0, "chatter"), (18000.0, "chatter")])
    assert not any("from below" in n for n in notes), notes
