"""Step convergence, the temperature law, self-heating, the sensor model and the dexel walls."""

from __future__ import annotations

import numpy as np
import pytest

from solver.errors import InvalidInputError
from solver.model import Cut, CutLaw, MillingSystem, ModalSet, Tool
from solver.simulate import SensorModel, ThermalModel, apply_sensor, simulate_cut
from solver.stability import LobeOptions, compute_lobes

from _simulate_kit import benchmark_system, modes, rpm


def _slot(law: CutLaw, machine: ModalSet, temperature: float = 25.0) -> MillingSystem:
    return MillingSystem(
        tool=Tool(diameter=0.008, flutes=1, helix=0.0, pitch=np.array([2 * np.pi])),
        law=law, machine=machine, workpiece=None,
        cut=Cut(radial_depth=0.008, feed_per_tooth=2e-4, down_milling=True, temperature=temperature))


def test_step_convergence_of_forces_and_indicator():
    system = benchmark_system(0.5)
    w, a = rpm(9000), 0.4e-3  # stable, decaying: the multiplier is well defined
    runs = {n: simulate_cut(system, w, a, revolutions=60, surface="angular", steps_per_tooth=n)
            for n in (50, 100, 200, 1600)}
    ref = runs[1600]
    # the state once per tooth period is sampled at the same instants whatever the step
    err = {n: np.abs(r.once_per_period[:, 0] - ref.once_per_period[:, 0]).max() for n, r in runs.items() if n != 1600}
    # predictor-corrector with first-order hold: second order in the step (a factor 4 per
    # halving; >= 3 leaves room for the non-smooth window entry)
    assert err[50] / err[100] > 3 and err[100] / err[200] > 3
    mean_err = {n: np.abs(r.mean_force - ref.mean_force).max() for n, r in runs.items() if n != 1600}
    assert mean_err[200] < mean_err[50] and mean_err[200] < 1e-3 * np.abs(ref.mean_force).max()
    mult_err = {n: abs(r.multiplier - ref.multiplier) for n, r in runs.items() if n != 1600}
    assert mult_err[200] < mult_err[50] and mult_err[200] < 2e-3


def test_preheating_raises_the_limit_as_the_temperature_law_says():
    # K(T) = K_std (c T)^-b with c = 1/25 per degC, b = 0.25: factor 1 at 25 degC and
    # 4^-0.25 = 0.707 at 100 degC, so the limit depth rises by 4^0.25 = 1.414
    law = CutLaw(K_t=6e8, K_r=2e8, temp_c=1 / 25.0, temp_b=0.25)
    cold = MillingSystem(**{**benchmark_system(0.05).__dict__, "law": law})
    hot = MillingSystem(**{**cold.__dict__, "cut": Cut(radial_depth=0.001, feed_per_tooth=1e-4,
                                                        down_milling=True, temperature=100.0)})
    w = rpm(12100)
    a25 = compute_lobes(cold, np.array([w]), 0.02, "sdm", LobeOptions(discretization=200)).depth_limit[0]
    def stable(system, a):
        return simulate_cut(system, w, a, revolutions=150, surface="angular").stable
    assert stable(cold, 0.95 * a25) and not stable(cold, 1.2 * a25)
    # at 100 degC the limit is 1.414 a25: stable 5 % below it, chatter 5 % above
    assert stable(hot, 1.2 * a25) and stable(hot, 0.95 * 1.414 * a25)
    assert not stable(hot, 1.05 * 1.414 * a25)


def test_self_heating_follows_the_lumped_heat_balance():
    law = CutLaw(K_t=8e8, K_r=1.7e8)
    system = _slot(law, ModalSet.concatenate())
    w, a, eta, C, G = rpm(16000), 1e-3, 0.2, 50.0, 20.0
    th = ThermalModel(heat_fraction=eta, heat_capacity=C, conductance=0.0)
    r = simulate_cut(system, w, a, revolutions=100, surface="angular", thermal=th, ramp_revolutions=0)
    # mean power of a one-flute slot: V * (1/2pi) * int_0^pi K_t a f sin(phi) dphi = V K_t a f / pi
    P = 0.004 * w * law.K_t * a * 2e-4 / np.pi
    rise = r.temperature[-1] - 25.0
    np.testing.assert_allclose(rise, eta * P * r.time[-1] / C, rtol=0.01)
    # with conduction: T0 + eta P / G (1 - exp(-t G / C)) (time constant C / G = 2.5 s; 10 s of
    # cutting at a coarse step: the heat balance does not depend on the step)
    th = ThermalModel(heat_fraction=eta, heat_capacity=C, conductance=G)
    r = simulate_cut(system, w, a, revolutions=int(10 * 16000 / 60), sample_rate=2000.0,
                     surface="angular", thermal=th, ramp_revolutions=0, steps_per_tooth=90)
    expected = eta * P / G * (1 - np.exp(-r.time[-1] * G / C))
    np.testing.assert_allclose(r.temperature[-1] - 25.0, expected, rtol=0.01)


def test_self_heating_softens_the_cut_through_the_temperature_law():
    law = CutLaw(K_t=8e8, K_r=1.7e8, temp_c=1 / 25.0, temp_b=0.25)
    system = _slot(law, ModalSet.concatenate())
    th = ThermalModel(heat_fraction=0.5, heat_capacity=5.0, conductance=0.0)
    r = simulate_cut(system, rpm(16000), 1e-3, revolutions=200, surface="angular", thermal=th, ramp_revolutions=0)
    T = r.temperature
    per_rev = int(r.sample_rate / r.spindle_freq)
    fy_start = np.abs(r.force_true[:per_rev, 1]).max()
    fy_end = np.abs(r.force_true[-per_rev:, 1]).max()
    # the peak force follows the law at the temperature reached (T varies by < 0.5 % over a rev)
    np.testing.assert_allclose(fy_end / fy_start, (T[-1] / T[0]) ** -0.25, rtol=5e-3)
    assert T[-1] > T[0] + 10


def test_sensor_resonance_noise_and_quantisation():
    fs = 50_000.0
    t = np.arange(20000) / fs
    x = 100.0 + 50.0 * np.sin(2 * np.pi * 300.0 * t)
    ideal = apply_sensor(x, fs, SensorModel())
    np.testing.assert_array_equal(ideal[:, 0], x)
    # a 3 kHz dynamometer passes 300 Hz with the gain 1 / (1 - r^2) of a lightly damped mode
    res = apply_sensor(x, fs, SensorModel(resonance=3000.0, damping_ratio=0.05))[:, 0]
    steady = res[5000:]
    gain = (steady.max() - steady.min()) / 100.0
    np.testing.assert_allclose(gain, 1 / (1 - 0.1**2), rtol=5e-3)
    np.testing.assert_allclose(steady.mean(), 100.0, atol=0.5)
    noisy = apply_sensor(x, fs, SensorModel(noise=2.0, seed=3))[:, 0]
    np.testing.assert_allclose(np.std(noisy - x), 2.0, rtol=0.03)
    q = apply_sensor(x, fs, SensorModel(full_scale=500.0, bits=16))[:, 0]
    lsb = 1000.0 / 2**16
    np.testing.assert_allclose(q / lsb, np.round(q / lsb), atol=1e-9)
    assert np.abs(q - x).max() <= lsb / 2 + 1e-12
    with pytest.raises(InvalidInputError):
        apply_sensor(x, fs, SensorModel(full_scale=-1.0))


def test_dexel_wall_records_the_tool_deflection_at_the_finishing_pass():
    # the wall at y = -R is cut at phi = pi, where the tool stands off by its y deflection: the
    # dexel heights of a compliant tool minus those of a rigid one must equal that deflection.
    # The radial edge force pushes the tool off the wall there even as the chip vanishes.
    law = CutLaw(K_t=8e8, K_r=1.7e8, K_re=4e4)
    rigid = simulate_cut(_slot(law, ModalSet.concatenate()), rpm(16000), 0.5e-3, revolutions=40)
    wall = rigid.surface.walls
    assert [w.name for w in wall] == ["y_minus", "y_plus"]
    # feed marks of a rigid tool: cusps f^2 / (8 R_t) between passes, R_t = R (1 - f / 2 pi R)^2
    # the radius of curvature of the trochoid at phi = pi (1.27 um), plus the sagitta s^2 / (8 R)
    # of the chords between edge positions one step s = 2 pi R / S apart (0.15 um)
    R, f, S = 0.004, 2e-4, rigid.steps_per_rev
    bound = f**2 / (8 * R * (1 - f / (2 * np.pi * R)) ** 2) + (2 * np.pi * R / S) ** 2 / (8 * R)
    dev0 = wall[0].deviation
    assert dev0.max() <= 1.02 * bound and dev0.max() > 0.9 * bound and dev0.min() >= -1e-9
    soft = _slot(law, modes((2834.0, 0.03, 1e7, (0, 1, 0))))
    r = simulate_cut(soft, rpm(16000), 0.5e-3, revolutions=40, steps_per_tooth=rigid.steps_per_rev)
    assert r.stable
    # flute 1 is at phi = 0 at t = 0 and passes phi = pi half a turn after each revolution starts
    tpi = (np.arange(30, 38) + 0.5) / r.spindle_freq
    uy_pi = np.interp(tpi, r.time, r.tool_displacement[:, 1])
    extra = r.surface.walls[0].deviation[0] - np.interp(r.surface.x, rigid.surface.x, dev0[0])
    late = extra[-len(extra) // 3 : -len(extra) // 10]
    # 2 % of the deflection: the deflection varies by less over the stationary passes
    np.testing.assert_allclose(late.mean(), uy_pi.mean(), rtol=0.02)
    assert uy_pi.mean() > 1e-6  # [m]: the stand-off is not negligible, so the test can fail


def test_invalid_input_names_the_field():
    system = benchmark_system(0.5)
    with pytest.raises(InvalidInputError, match="axial_depth"):
        simulate_cut(system, rpm(9000), -1.0)
    with pytest.raises(InvalidInputError, match="revolutions"):
        simulate_cut(system, rpm(9000), 1e-3, revolutions=1, sample_rate=100.0)
