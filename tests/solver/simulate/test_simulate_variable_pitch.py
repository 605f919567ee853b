"""Uneven flute pitch in the simulation: flute order and the stable/chatter transition.

Convention (solver.model.Tool): pitch[j] is the angle from flute j to flute j+1 in
cutting order, so flute j lags flute 1 by flute_angles[j] (phi_j = Omega t - flute_angles[j]) and
removes the surface that flute j-1 left pitch[j-1] / Omega earlier. The cutter 60/80/100/120 deg
is not a rotation of its mirror image, so a simulation with the flutes in the opposite order
would cut a different chip sequence and have different limits.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.model import Cut, CutLaw, MillingSystem, Tool
from solver.simulate import simulate_cut
from solver.stability import LobeOptions, compute_lobes

from _simulate_kit import modes, rpm

PITCH_DEG = [60.0, 80.0, 100.0, 120.0]


def cutter(pitch_deg, radial_ratio, machine) -> MillingSystem:
    return MillingSystem(
        tool=Tool(diameter=0.02, flutes=4, helix=0.0, pitch=np.radians(pitch_deg)),
        law=CutLaw(K_t=6e8, K_r=2e8),
        machine=machine,
        workpiece=None,
        cut=Cut(radial_depth=radial_ratio * 0.02, feed_per_tooth=1e-4, down_milling=True),
    )


def test_each_flute_lags_flute_one_and_cuts_the_chip_of_the_pitch_before_it():
    # a near-rigid machine (1e12 N/m): the chip is the kinematic one. In half-immersion down
    # milling (phi from 90 to 180 deg) flute j's chip peaks at entry at its feed, the distance
    # the tool advanced since flute j-1 passed: f_z N pitch[j-1] / 360
    stiff = modes((3000.0, 0.05, 1e12, (1, 0, 0)), (3000.0, 0.05, 1e12, (0, 1, 0)))
    system = cutter(PITCH_DEG, 0.5, stiff)
    omega = rpm(6000.0)
    res = simulate_cut(system, omega, 0.002, revolutions=20, surface="angular",
                       sample_rate=200000.0)
    late = res.time > 0.5 * res.time[-1]  # after the feed ramp
    chip = res.chip_thickness[late]
    expected = 1e-4 * 4 * np.roll(PITCH_DEG, 1) / 360.0
    # the peak is sampled within one output sample (0.18 deg) of entry: cos error < 1e-5; the
    # entry bin's window weight and the angle rounding to the internal step keep it within 1 %
    np.testing.assert_allclose(chip.max(axis=0), expected, rtol=0.01)
    # and flute j cuts only while Omega t - flute_angles[j] lies in the immersion (+- 1 deg)
    angles = np.radians(np.concatenate([[0.0], np.cumsum(PITCH_DEG)[:-1]]))
    phi = np.degrees(np.mod(omega * res.time[late][:, None] - angles[None, :], 2 * np.pi))
    outside = (phi < 89.0) | (phi > 181.0)
    assert np.all(chip[outside] == 0.0)
    assert np.all(chip[(phi > 91.0) & (phi < 179.0)] > 0.0)


# the benchmark mode (922 Hz, zeta = 0.011, 1.34e6 N/m in x) in a slot: at these speeds the
# mirrored cutter's SDM limits are 20-27 % away (0.62, 1.02, 0.47 mm against 0.51, 0.80,
# 0.54 mm), far outside the +-5 % bracket
SLOT_SPEEDS_RPM = [5000.0, 10000.0, 16500.0]


@pytest.mark.parametrize("speed_rpm", SLOT_SPEEDS_RPM)
def test_transition_of_an_asymmetric_cutter_agrees_with_sdm(speed_rpm):
    # The linear stability boundary governs the simulation only while every flute stays in the
    # cut: with uneven pitch the forced vibration differs from flute to flute, and on this
    # lightly damped mode it lifts some flutes out of the cut below the linear limit at many
    # speeds and immersions (there the simulation's transition is a nonlinear one). At the
    # speeds chosen here no flute leaves the cut at 0.95 x the limit, which is checked first.
    system = cutter(PITCH_DEG, 1.0, modes((922.0, 0.011, 1340049.6, (1, 0, 0))))
    omega = rpm(speed_rpm)
    # SDM with 100 steps per mean tooth period: converged to ~0.2 % on this cutter
    limit = compute_lobes(system, np.array([omega]), 0.02, "sdm",
                          LobeOptions(discretization=100)).depth_limit[0]
    mirrored = compute_lobes(cutter(PITCH_DEG[::-1], 1.0, system.machine), np.array([omega]), 0.02,
                             "sdm", LobeOptions(discretization=100)).depth_limit[0]
    assert abs(mirrored / limit - 1) > 0.1
    below = simulate_cut(system, omega, 0.95 * limit, revolutions=100, surface="angular")
    late = below.time > 0.5 * below.time[-1]
    angles = np.concatenate([[0.0], np.cumsum(np.radians(PITCH_DEG))[:-1]])
    phi = np.mod(omega * below.time[late][:, None] - angles[None, :], 2 * np.pi)
    inside = (phi > 0.05) & (phi < np.pi - 0.05)  # the slot: 0 to 180 deg
    assert np.all(below.chip_thickness[late][inside] > 0.0), "a flute left the cut"
    above = simulate_cut(system, omega, 1.05 * limit, revolutions=100, surface="angular")
    assert below.stable and not above.stable, (limit, below.sims_ratio, above.sims_ratio)
