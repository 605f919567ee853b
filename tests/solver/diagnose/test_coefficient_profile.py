"""The calibration's loose coefficient direction is profiled over the campaign's cuts."""

from types import SimpleNamespace

import numpy as np
import pytest

from solver.diagnose import simulated
from solver.diagnose.simulated import State

KT_TRUE, KR_TRUE = 900e6, 260e6


class FakeSimulator:
    """Per-cut 'features' that are the cut's log-likelihood under the state's coefficients: the
    cuts at the reference temperature favour the true Kt, Kr; a hot cut favours something else."""

    def __init__(self, cases):
        self.cases = cases
        self.runs = 0

    def run(self, state, idx):
        self.runs += 1
        c = state.system["cutting"]
        kt, kr = c["kt_n_per_mm2"] * 1e6, c["kr_n_per_mm2"] * 1e6
        out = {}
        for i in idx:
            target = (KT_TRUE, KR_TRUE) if self.cases[i].temperature == 25.0 else (0.5 * KT_TRUE, KR_TRUE)
            out[i] = -(((kt - target[0]) / 30e6) ** 2 + ((kr - target[1]) / 30e6) ** 2)
        return out


def _base(kt, kr):
    return State({"cutting": {"kt_n_per_mm2": kt * 1e-6, "kr_n_per_mm2": kr * 1e-6,
                              "kte_n_per_mm": 0.0, "kre_n_per_mm": 0.0}})


@pytest.fixture
def profile(monkeypatch):
    monkeypatch.setattr(simulated, "cut_loglik", lambda case, sim, scatter, flutes: sim)
    monkeypatch.setattr(simulated, "stable_force_cuts", lambda cases, t_ref=None: [])
    cases = [SimpleNamespace(temperature=t, features=None, zero_offsets=None) for t in [25.0] * 6 + [100.0]]

    def run(K0, cov, edges=(0.0, 0.0), gradient=None, target=None, both=False):
        # gradient: that of the cuts' mean log limit (None: no cut has a limit, the eigenvector is stepped)
        monkeypatch.setattr(simulated, "limit_gradient", lambda cases, state, idx: gradient)
        sim = FakeSimulator(cases) if target is None else target(cases)
        base = _base(*K0)
        base.system["cutting"].update(kte_n_per_mm=edges[0] * 1e-3, kre_n_per_mm=edges[1] * 1e-3)
        sims0 = sim.run(base, range(len(cases)))
        ff = SimpleNamespace(cov=cov if cov.shape == (4, 4) else np.pad(cov, ((0, 2), (0, 2))))
        notes = []
        st, sims = simulated.profile_coefficients(sim, cases, base, sims0, ff, 2, 25.0, notes, both=both)
        c = st.system["cutting"]
        run.edges = np.array([c["kte_n_per_mm"], c["kre_n_per_mm"]]) * 1e3
        return np.array([c["kt_n_per_mm2"], c["kr_n_per_mm2"]]) * 1e6, sims, notes, sim

    return run


def test_a_coefficient_error_along_the_loose_direction_is_profiled_away(profile):
    # the forces fixed Kt + Kr, the loose direction is Kt - Kr; the calibration is 100 N/mm2 off along it
    v, u = np.array([1.0, -1.0]) / np.sqrt(2), np.array([1.0, 1.0]) / np.sqrt(2)
    K0 = np.array([KT_TRUE, KR_TRUE]) + 100e6 * v
    cov = (80e6) ** 2 * np.outer(v, v) + (5e6) ** 2 * np.outer(u, u)
    K, sims, notes, _ = profile(K0, cov)
    assert np.linalg.norm(K - [KT_TRUE, KR_TRUE]) < 0.3 * np.linalg.norm(K0 - [KT_TRUE, KR_TRUE])
    # the move stays on the loose direction: the well-determined combination Kt + Kr is unchanged
    assert abs((K - K0) @ u) < 1e-3 * KT_TRUE
    assert set(sims) == set(range(7))  # the baseline's simulations cover every cut
    assert any("profiled" in n for n in notes)


def test_the_hot_cut_does_not_pull_the_reference_coefficients(profile):
    v = np.array([1.0, 0.0])
    K0 = np.array([KT_TRUE, KR_TRUE])
    cov = (80e6) ** 2 * np.outer(v, v) + (1e6) ** 2 * np.eye(2)
    K, *_ = profile(K0, cov)
    assert abs(K[0] - KT_TRUE) < 0.02 * KT_TRUE


def test_a_tight_calibration_is_kept(profile):
    K0 = np.array([KT_TRUE * 1.05, KR_TRUE])
    K, _, notes, sim = profile(K0, (1e6) ** 2 * np.eye(2))
    np.testing.assert_allclose(K, K0)
    assert sim.runs == 1 and not notes


def test_fitted_edge_terms_follow_the_step_by_their_regression(profile):
    # a fit of four coefficients: Kte falls 20 N/m for every N/mm2 that Kt rises (the mean forces
    # trade one for the other), Kre is independent
    sd_kt, slope = 60e6, -20e3 / 1e6
    cov = np.diag([sd_kt**2, (2e6) ** 2, 0.0, (3e3) ** 2])
    cov[0, 2] = cov[2, 0] = slope * sd_kt**2
    cov[2, 2] = slope**2 * sd_kt**2 + (1e2) ** 2
    K0, E0 = np.array([KT_TRUE + 90e6, KR_TRUE]), np.array([30e3, 15e3])
    K, *_ = profile(K0, cov, E0)
    dK = K - K0
    assert abs(K[0] - KT_TRUE) < 0.3 * 90e6
    np.testing.assert_allclose(profile.edges, [E0[0] + slope * dK[0], E0[1]], rtol=1e-6)


class KtOnlySimulator(FakeSimulator):
    """Cuts that observe Kt alone (their limits), as chatter cuts of one direction do."""

    def run(self, state, idx):
        self.runs += 1
        kt = state.system["cutting"]["kt_n_per_mm2"] * 1e6
        return {i: -(((kt - KT_TRUE) / 30e6) ** 2) for i in idx}


def test_an_even_calibration_is_stepped_where_the_limits_look(profile):
    # forces leave Kt and Kr equally loose (no least-determined eigenvector); the limits depend on
    # Kt alone: the step goes along S grad = Kt, and finds the true Kt
    cov = (80e6) ** 2 * np.eye(2)
    K0 = np.array([KT_TRUE + 100e6, KR_TRUE + 50e6])
    K, _, notes, _ = profile(K0, cov, gradient=np.array([-1.0 / KT_TRUE, 0.0]), target=KtOnlySimulator)
    assert abs(K[0] - KT_TRUE) < 0.3 * 100e6
    assert K[1] == pytest.approx(K0[1])  # Kr, which the limits do not see, keeps its calibration
    assert any("zero-order limits" in n for n in notes)


def test_both_directions_are_stepped_where_edge_terms_leave_kt_and_kr_loose(profile):
    # a four-coefficient fit leaves Kt and Kr loose alike; the limits' gradient points along Kt, the
    # error lies along both: one direction moves Kt alone, both find Kr too
    cov = (80e6) ** 2 * np.eye(2)
    K0 = np.array([KT_TRUE + 100e6, KR_TRUE + 100e6])
    g = np.array([-1.0 / KT_TRUE, 0.0])
    one, _, _, _ = profile(K0, cov, gradient=g)
    K, _, notes, _ = profile(K0, cov, gradient=g, both=True)
    assert one[1] == pytest.approx(K0[1])
    assert abs(K[0] - KT_TRUE) < 0.3 * 100e6 and abs(K[1] - KR_TRUE) < 0.3 * 100e6
    assert any("along the other direction" in n for n in notes)


def test_limits_the_calibration_fixes_tightly_are_not_profiled(profile):
    # a calibration sd of 0.1 % of Kt moves the limits by far less than 1 %
    cov = (0.9e6) ** 2 * np.eye(2)
    K0 = np.array([KT_TRUE, KR_TRUE])
    K, _, notes, sim = profile(K0, cov, gradient=np.array([-1.0 / KT_TRUE, 0.0]))
    np.testing.assert_allclose(K, K0)
    assert sim.runs == 1 and not notes


def test_the_limit_gradient_obeys_the_scaling_of_the_zero_order_limit():
    # scaling Kt and Kr together by s scales every zero-order limit by 1/s: grad . K = -1
    from solver import spec

    doc = {"tool": {"diameter_mm": 12.0, "flutes": 2},
           "cutting": {"kt_n_per_mm2": 800.0, "kr_n_per_mm2": 240.0},
           "machine": {"modes": [{"frequency_hz": 900.0, "damping_ratio": 0.03, "stiffness_n_per_m": 8e6,
                                  "direction": "x"},
                                 {"frequency_hz": 950.0, "damping_ratio": 0.03, "stiffness_n_per_m": 9e6,
                                  "direction": "y"}]}}
    op = spec.Operation(radial_depth_mm=6.0, feed_per_tooth_mm=0.1, milling="down")
    cases = [SimpleNamespace(variant="block", operation=op, rpm=rpm) for rpm in (3000.0, 5200.0, 8000.0)]
    g = simulated.limit_gradient(cases, State(doc), [0, 1, 2])
    K = np.array([800e6, 240e6])
    assert g is not None and g @ K == pytest.approx(-1.0, abs=0.02)
    assert g[0] < 0  # a larger Kt lowers the limits


def test_the_parabola_vertex_is_the_maximum_through_three_points():
    from solver.diagnose.simulated import parabola_vertex

    f = lambda x: -2.0 * (x - 0.7) ** 2 + 3.0  # noqa: E731
    assert parabola_vertex([0.0, 1.0, 2.0], [f(0.0), f(1.0), f(2.0)]) == pytest.approx(0.7)
    assert parabola_vertex([0.0, 1.0, 2.0], [0.0, -1.0, 0.0]) is None  # a minimum
    assert parabola_vertex([0.0, 1.0, 2.0], [0.0, 1.0, 1.9]) == 2.0  # clipped to the bracket


def test_an_effect_is_fitted_with_the_coefficients_profiled_again_from_the_calibration(profile, monkeypatch):
    from solver.diagnose import hypotheses

    monkeypatch.setattr(simulated, "limit_gradient", lambda cases, state, idx: None)
    # cuts 0-5 favour the true coefficients; cut 6 (at the reference temperature too) favours half Kt
    cases = [SimpleNamespace(temperature=25.0, features=None, zero_offsets=None) for _ in range(7)]

    class Sim(FakeSimulator):
        def run(self, state, idx):
            self.runs += 1
            c = state.system["cutting"]
            kt, kr = c["kt_n_per_mm2"] * 1e6, c["kr_n_per_mm2"] * 1e6
            return {i: -(((kt - (KT_TRUE if i < 6 else 0.5 * KT_TRUE)) / 30e6) ** 2 + ((kr - KR_TRUE) / 30e6) ** 2)
                    for i in idx}

    v = np.array([1.0, 0.0])
    ff = SimpleNamespace(K=np.array([KT_TRUE + 60e6, KR_TRUE, 0.0, 0.0]),
                         cov=np.pad((80e6) ** 2 * np.outer(v, v) + 1e10 * np.eye(2) * 1e-6, ((0, 2), (0, 2))))
    moved = _base(KT_TRUE - 150e6, KR_TRUE)  # where the baseline's own profile left them
    moved.sensor = {"frequency_hz": 1650.0, "damping_ratio": 0.04}
    ctx = SimpleNamespace(ff=ff, cases=cases, sim=Sim(cases), flutes=2, t_ref=25.0)
    held_out = hypotheses.reprofiled(ctx, moved, [6], "sensor_dynamics")
    kt = held_out.system["cutting"]["kt_n_per_mm2"] * 1e6
    assert abs(kt - KT_TRUE) < 25e6  # from the calibration's 960, not the baseline's 750
    assert held_out.sensor == moved.sensor  # the effect is kept
    with_all = hypotheses.reprofiled(ctx, moved, [], "sensor_dynamics")
    assert with_all.system["cutting"]["kt_n_per_mm2"] * 1e6 < kt - 5e6  # cut 6 pulls only when not held out
    ctx.ff = None
    assert hypotheses.reprofiled(ctx, moved, [], "sensor_dynamics") is moved


def test_the_line_search_steps_clips_and_takes_the_vertex():
    from solver.diagnose.simulated import line_search

    calls = []

    def score(t):
        calls.append(t)
        return None if t < -1.5 else -((t - 0.7) ** 2)

    # steps -2 (no model there), -1, +1, +2 clipped to +1.2; then the vertex of -1, 0, 1... of 0, 1, 1.2
    best, sc = line_search(score, score0=-(0.7**2), clip=lambda t: min(t, 1.2))
    assert best == pytest.approx(0.7, abs=1e-9) and sc == pytest.approx(0.0, abs=1e-12)
    assert calls == [-2.0, -1.0, 1.0, 1.2, pytest.approx(0.7)]
    # clipped onto one point, a step is simulated once
    calls.clear()
    line_search(score, score0=-1.0, clip=lambda t: max(min(t, 0.5), -0.5))
    assert sorted(calls[:2]) == [-0.5, 0.5] and len(set(round(c, 9) for c in calls)) == len(calls)
