"""Start points of the workpiece-mode search against the zero-order characteristic equation of one
mode, and the averaged directional factors against a quadrature of the instantaneous ones."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import integrate, optimize

from solver import spec
from solver.diagnose.hypotheses import START_DAMPING, average_directional, hopf_ratio, ladder_limit, mode_starts


def _instantaneous(phi: float, kr: float) -> tuple[float, float]:
    """a_xx, a_yy of the time-varying directional matrix (Altintas), x feed, y normal."""
    return (-(math.sin(2 * phi) + kr * (1 - math.cos(2 * phi))),
            math.sin(2 * phi) - kr * (1 + math.cos(2 * phi)))


@pytest.mark.parametrize("entry, exit_, kr", [(0.0, math.pi, 0.3), (math.acos(0.0), math.pi, 0.33),
                                               (0.0, math.acos(0.5), 0.25)])
def test_average_directional_is_the_integral_of_the_instantaneous_factors(entry, exit_, kr):
    axx, ayy = average_directional(entry, exit_, kr)
    qx = integrate.quad(lambda p: _instantaneous(p, kr)[0], entry, exit_)[0]
    qy = integrate.quad(lambda p: _instantaneous(p, kr)[1], entry, exit_)[0]
    assert axx == pytest.approx(qx, rel=1e-9, abs=1e-12)
    assert ayy == pytest.approx(qy, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("zeta", [0.01, 0.03])
@pytest.mark.parametrize("r_true", [1.004, 1.02, 1.06, 1.15])
def test_hopf_ratio_solves_the_single_mode_characteristic_equation(zeta, r_true):
    """A mode fn chatters at fc = r fn on a lobe whose tooth frequency follows from the phase of
    G(fc); the ratio recovered from (fc, tooth frequency) alone puts the characteristic equation
    1 - (N a Kt alpha / 4 pi)(1 - exp(-i w T)) G = 0 at zero with the limit of the same relation."""
    fn, k, flutes, kt, alpha = 640.0, 3e6, 2, 8e8, -1.2
    fc = r_true * fn
    g = 1.0 / (k * (1 - r_true**2 + 2j * zeta * r_true))
    # lobe j: omega_c T = eps + 2 pi j, with eps from the phase of G (independent of the method)
    psi = math.atan2(g.imag, g.real)
    eps = (3 * math.pi + 2 * psi) % (2 * math.pi)
    tooth = fc / (3 + eps / (2 * math.pi))  # lobe j = 3
    r = hopf_ratio(fc, tooth, zeta)
    assert r == pytest.approx(r_true, rel=1e-9)
    # the limit of the same mode from its real part, as the start points take it
    a_lim = 2 * math.pi / (flutes * kt * alpha * g.real)
    assert a_lim > 0
    w = 2 * math.pi * fc
    char = 1 - flutes * a_lim * kt * alpha / (4 * math.pi) * (1 - np.exp(-1j * w / tooth)) * g
    assert abs(char) < 1e-9


def test_hopf_ratio_below_the_mode_when_the_phase_asks_for_it():
    """With a positive directional factor a mode chatters below its natural frequency (Re G > 0):
    the relation gives r < 1 there."""
    zeta, r_true = 0.02, 0.97
    g = 1.0 / (1 - r_true**2 + 2j * zeta * r_true)
    psi = math.atan2(g.imag, g.real)
    eps = (math.pi + 2 * psi) % (2 * math.pi)
    fc = 600.0
    tooth = fc / (2 + eps / (2 * math.pi))
    assert hopf_ratio(fc, tooth, zeta) == pytest.approx(r_true, rel=1e-9)


def _one_mode_lobe(fn, k, zeta, alpha, flutes, kt, tooth_hz):
    """Chatter frequency [Hz] and limit [m] of one mode at one speed, from the roots of the
    imaginary part of the zero-order characteristic equation (the critical root: least depth)."""
    def product(f):
        r = f / fn
        g = 1.0 / (k * (1 - r**2 + 2j * zeta * r))
        return (1 - np.exp(-2j * np.pi * f / tooth_hz)) * g

    grid = np.linspace(0.7 * fn, 1.3 * fn, 6001)
    im = np.array([product(f).imag for f in grid])
    best = None
    for a, b, ya, yb in zip(grid, grid[1:], im, im[1:]):
        if ya * yb < 0:
            f = optimize.brentq(lambda x: product(x).imag, a, b, xtol=1e-12)
            depth = 4 * np.pi / (flutes * kt * alpha * product(f).real)
            if depth > 0 and (best is None or depth < best[1]):
                best = (f, depth)
    return best


def _ladder_context(fn, k, zeta, rpm, read=0):
    """A depth ladder of one mode's cuts at ``rpm``, its chatter read ``read`` teeth off the mode's
    own frequency (the largest member of the comb), and the context mode_starts reads."""
    flutes, kt, kr_ratio = 2, 8.0e8, 0.33
    op = spec.Operation(radial_depth_mm=6.0, feed_per_tooth_mm=0.1, milling="down")
    entry, exit_ = math.pi / 2, math.pi  # half immersion, down milling
    alpha_y = average_directional(entry, exit_, kr_ratio)[1]
    tooth = flutes * rpm / 60.0
    fc, a_lim = _one_mode_lobe(fn, k, zeta, alpha_y, flutes, kt, tooth)

    def case(depth, label):
        return SimpleNamespace(variant="bar", rpm=rpm, temperature=25.0, operation=op, depth=depth, label=label,
                               chatter_freq=fc + read * tooth if label == "chatter" else float("nan"))

    cases = [case(0.5 * a_lim, "stable"), case(0.9 * a_lim, "stable"), case(1.1 * a_lim, "chatter"),
             case(1.6 * a_lim, "chatter")]
    ctx = SimpleNamespace(cases=cases, tool=SimpleNamespace(diameter_mm=12.0), K=np.array([kt, kr_ratio * kt]),
                          flutes=flutes)
    return ctx, fc, a_lim


def test_mode_starts_recover_a_single_mode_from_its_chatter_cut_and_ladder():
    fn, k, zeta = 635.0, 2.6e6, 0.02
    ctx, fc, a_lim = _ladder_context(fn, k, zeta, 15240.0)

    assert ladder_limit(ctx, 2) == pytest.approx(a_lim, rel=1e-12)
    starts = mode_starts(ctx, 2)
    assert zeta in START_DAMPING
    near = [(f, kk) for f, kk, z, d in starts if z == zeta and d == "y" and abs(f / fn - 1) < 1e-3]
    assert near, starts
    assert near[0][1] == pytest.approx(k, rel=1e-3)
    # x along the feed has a positive factor at this immersion: it could only chatter below its
    # natural frequency, which the recorded phase does not give
    assert {d for _, _, _, d in starts} == {"y"}
    assert all(f < fc for f, _, _, _ in starts)


@pytest.mark.parametrize("read", [-1, 0, 1])
def test_at_low_speed_the_starts_read_the_chatter_combs_neighbours_too(read):
    """1070 rpm, two flutes: the comb's teeth 36 Hz apart, under 15 % of the chatter frequency;
    whether the recording's largest peak is the mode's own member or a neighbour, a start sits
    on the mode."""
    fn, k, zeta = 635.0, 2.6e6, 0.02
    ctx, fc, _ = _ladder_context(fn, k, zeta, 1070.0, read=read)
    starts = mode_starts(ctx, 2)
    near = [kk for f, kk, z, d in starts if z == zeta and d == "y" and abs(f / fn - 1) < 1e-3]
    assert near and near[0] == pytest.approx(k, rel=1e-3), (fc, starts)
    # the recorded member and its two neighbours, each read by the phase and by the lobe's bottom
    fs = [f for f, _, z, d in starts if z == zeta and d == "y"]
    tooth, r = 2 * 1070.0 / 60.0, fc / fn
    assert len(fs) == 6
    for j in (-1, 0, 1):
        assert min(abs(f - (fc + (read + j) * tooth) / r) for f in fs) < 1e-6 * fn


def test_at_high_speed_the_starts_read_the_recorded_member_only():
    ctx, _, _ = _ladder_context(635.0, 2.6e6, 0.02, 15240.0)
    starts = mode_starts(ctx, 2)
    assert len([s for s in starts if s[2] == 0.02 and s[3] == "y"]) == 2  # the phase and the lobe's bottom


def test_the_ladder_of_a_cut_is_its_workpiece_speed_temperature_and_cut():
    from solver.diagnose.hypotheses import ladder

    op = SimpleNamespace(radial_depth_mm=6.0, feed_per_tooth_mm=0.1, milling="down")
    other_feed = SimpleNamespace(radial_depth_mm=6.0, feed_per_tooth_mm=0.05, milling="down")

    def case(variant, rpm, depth, label, temperature=25.0, operation=op):
        return SimpleNamespace(variant=variant, rpm=rpm, temperature=temperature, operation=operation,
                               depth=depth, label=label)

    cases = [case("bar", 1070.0, 0.5e-3, "stable"), case("bar", 1070.0, 1e-3, "chatter"),
             case("bar", 1070.0, 1.5e-3, "chatter"), case("block", 1070.0, 1e-3, "chatter"),
             case("bar", 15240.0, 1e-3, "chatter"), case("bar", 1070.0, 1e-3, "chatter", temperature=100.0),
             case("bar", 1070.0, 1e-3, "stable", operation=other_feed), case("bar", 1070.0, 2e-3, None)]
    ctx = SimpleNamespace(cases=cases)
    assert ladder(ctx, 1) == [0, 1, 2]
    assert ladder(ctx, 3) == [3]
