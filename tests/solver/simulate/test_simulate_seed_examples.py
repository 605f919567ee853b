"""The seed paper's three simulations (section 3.6, figs. 11-13), reproduced in kind on its
set-up (one flute, D8, slot, f_z = 0.2 mm, the nominal model of the seed campaign), with the
depths read off that model's own lobes: the limit is about 1.7 mm at 16400 rpm and 1.55 mm at
17800 rpm (``test_seed_depths_are_on_the_right_side_of_the_lobes``)."""

from __future__ import annotations

import numpy as np
import pytest

from solver import spec
from solver.api import solve_simulation
from solver.stability import LobeOptions, compute_lobes

from _simulate_kit import example_request, rpm

MACHINE_MODE_HZ = 2834.0
WORKPIECE_MODE_HZ = 408.0


def _per_pass_max_chip(result: spec.SimulationResult) -> np.ndarray:
    """Largest chip of each tooth pass (one flute: one pass per revolution) [mm]."""
    chip = np.asarray(result.chip_thickness_per_flute_mm[0])
    per_rev = result.sample_rate_hz / result.tooth_frequency_hz
    n = int(len(chip) // per_rev)
    return np.array([chip[int(i * per_rev) : int((i + 1) * per_rev)].max() for i in range(n)])


@pytest.fixture(scope="module")
def results():
    names = ["simulate_seed_stable_16400rpm", "simulate_seed_chatter_17800rpm",
             "simulate_seed_supple_workpiece_16400rpm"]
    return {n: solve_simulation(example_request(n)) for n in names}


def test_seed_depths_are_on_the_right_side_of_the_lobes():
    req = example_request("simulate_seed_stable_16400rpm")
    system = spec.system_to_si(req.system, req.operation)
    lobes = compute_lobes(system, np.array([rpm(16400), rpm(17800)]), 0.01, "sdm",
                          LobeOptions(discretization=100))
    assert 0.5e-3 < lobes.depth_limit[0]
    assert lobes.depth_limit[1] < 2.0e-3


def test_stable_cut_converges_to_the_stationary_chip(results):
    r = results["simulate_seed_stable_16400rpm"]
    assert r.stable
    assert r.indicators.sims_ratio < 0.10 and r.chatter_frequency_hz is None
    chips = _per_pass_max_chip(r)
    # stationary evolution of a slot: the largest chip of every pass is the feed per tooth
    # (f_z sin 90 deg); 2e-3: the 50 kHz samples miss the 90 deg point by up to 1 deg
    np.testing.assert_allclose(chips[-20:], 0.2, rtol=2e-3)
    # the state once per tooth converges to a fixed point: its pass-to-pass change falls by
    # orders of magnitude between the end of the entry and the end of the run
    x = np.asarray(r.once_per_tooth.x_m)
    early, late = np.abs(np.diff(x[25:45])).max(), np.abs(np.diff(x[-20:])).max()
    assert late < 1e-3 * early
    assert late < 1e-9  # [m], against a static deflection of several um


def test_cut_above_the_limit_chatters_near_the_machine_mode(results):
    r = results["simulate_seed_chatter_17800rpm"]
    assert not r.stable
    assert r.indicators.sims_ratio > 0.10
    # the vibration chatters at the machine mode, shifted by the cut by a few percent at most
    assert abs(r.chatter_frequency_hz - MACHINE_MODE_HZ) < 0.05 * MACHINE_MODE_HZ
    # in the force spectrum the peak near the mode is among the two largest chatter peaks (the
    # other being its companion f_c + 3 f_tooth, as strong, because a chattering one-flute slot
    # modulates the chip strongly)
    chatter = [p for p in r.spectrum.peaks if p.kind == "chatter"][:2]
    assert any(abs(p.frequency_hz - MACHINE_MODE_HZ) < 0.05 * MACHINE_MODE_HZ for p in chatter)
    # the chip does not converge: after the entry it grows far above the feed and the tool
    # leaves the cut on some passes (zero chip: multiple regeneration)
    chips = _per_pass_max_chip(r)
    assert chips[-50:].min() > 1.3 * 0.2
    c = np.asarray(r.chip_thickness_per_flute_mm[0])
    t = np.arange(c.size) / r.sample_rate_hz
    phi = np.mod(2 * np.pi * r.tooth_frequency_hz * t, 2 * np.pi)  # flute 1 starts at phi = 0
    inside = (phi > 0.3) & (phi < np.pi - 0.3) & (t > 0.5 * t[-1])
    # a stationary slot never has a zero chip between 0.3 rad and pi - 0.3 rad (f sin phi > 0.06 mm)
    assert (c[inside] == 0.0).mean() > 0.02


def test_supple_workpiece_chatters_at_the_workpiece_mode(results):
    r = results["simulate_seed_supple_workpiece_16400rpm"]
    stiff = results["simulate_seed_stable_16400rpm"]
    assert stiff.stable and not r.stable
    assert r.indicators.sims_ratio > 0.10
    assert abs(r.chatter_frequency_hz - WORKPIECE_MODE_HZ) < 0.05 * WORKPIECE_MODE_HZ
    top = max((p for p in r.spectrum.peaks if p.kind == "chatter"), key=lambda p: p.amplitude_n)
    assert abs(top.frequency_hz - WORKPIECE_MODE_HZ) < 0.05 * WORKPIECE_MODE_HZ
    # the workpiece itself vibrates (its displacement is recorded and far from zero)
    assert np.ptp(r.signals["workpiece_x_m"]) > 1e-5
