"""Joint identification of a campaign with FRFs at several axis positions: a synthetic campaign
from a known multi-body machine with perturbed joints gives them back."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.dynamics.multibody import TOOL_TIP, seed_machine
from solver.identify.report import solve_identification
from solver.identify.synthetic import multibody_campaign
from solver.io import CampaignError, read_campaign, write_campaign

#: the perturbed joints: the cutter's bending in its holder (tool-point mode near 2.8 kHz), a
#: spindle bearing and the x guides, whose lever arm to the tool changes with the axes
TRUTH = {"shrink_fit.k3": 1.5e4 * 1.2, "shrink_fit.k4": 1.5e4 * 0.85, "shrink_fit.c3": 0.02 * 1.3,
         "shrink_fit.c4": 0.02 * 0.8, "x_guides.k5": 6e7 * 1.25, "rear_bearing.k3": 8e6 * 0.8}
FIT_AT = [{"x": -100.0, "y": 0.0}, {"x": 100.0, "y": 200.0}, {"x": 0.0, "y": 100.0}]
FREQ = np.linspace(50.0, 4000.0, 100)
NOISE = 0.025


@pytest.fixture(scope="module")
def fitted():
    nominal = seed_machine()
    truth = nominal.with_parameters(TRUTH)
    data = multibody_campaign(truth, nominal, *TOOL_TIP, FIT_AT, FREQ, noise=NOISE, seed=3, free=list(TRUTH))
    return truth, data, solve_identification(data, lobe_method=None)


def test_the_fit_recovers_the_perturbed_joints_within_5_percent(fitted):
    truth, data, report = fitted
    j = report.joints
    assert j is not None and [p.name for p in j.parameters] == list(TRUTH)
    for p in j.parameters:
        assert abs(p.identified / TRUTH[p.name] - 1) < 0.05, p
        # the nominal was 15-30 % off: the fit moved every parameter
        assert abs(p.nominal / TRUTH[p.name] - 1) > 0.1
        # the Jacobian's standard deviation is of the order of the actual error (noise 2.5 %)
        assert p.relative_sd is not None and p.relative_sd < 0.05
        assert p.interval_95[0] < p.identified < p.interval_95[1]
    errors = [abs(np.log(p.identified / TRUTH[p.name])) / p.relative_sd for p in j.parameters]
    assert max(errors) < 4.0
    # the residual falls to the noise: log-magnitude and phase errors of NOISE / sqrt 2 each, an
    # RMS of |log(H / H_measured)| of NOISE
    assert j.final_cost == pytest.approx(NOISE, rel=0.15) and j.initial_cost > 5 * NOISE
    assert j.positions == [{"x": -100.0, "y": 0.0}, {"x": 100.0, "y": 200.0}, {"x": 0.0, "y": 100.0}]
    assert len(j.frfs) == 6


def test_the_identified_machine_predicts_the_tool_point_modes_at_a_position_not_fitted(fitted):
    truth, data, report = fitted
    mb = report.joints.multibody
    model = mb.to_model()
    at = {"x": 0.15, "y": 0.3}
    body, point = mb.tool_body, tuple(v * 1e-3 for v in mb.tool_point_mm)
    got, want = model.modes(body, point, at), truth.modes(*TOOL_TIP, at)
    # the compliant modes at the tool point (within a factor 10 of the most compliant one)
    flex = lambda m: np.sort(m.omega_n[m.stiffness < 10 * m.stiffness.min()])  # noqa: E731
    assert flex(got).size == flex(want).size >= 2
    np.testing.assert_allclose(flex(got), flex(want), rtol=0.01)
    # and the nominal machine does not (the test can fail)
    nominal = seed_machine().modes(*TOOL_TIP, at)
    assert np.max(np.abs(flex(nominal) / flex(want) - 1)) > 0.03


def test_the_identified_machine_is_an_atlas_machine(fitted):
    from solver.atlas.spec import MultibodySpec

    _, _, report = fitted
    doc = json.loads(report.model_dump_json())["joints"]["multibody"]
    mb = MultibodySpec.model_validate(doc)
    shrink = next(j for j in mb.joints if j.name == "shrink_fit")
    k3 = next(p for p in report.joints.parameters if p.name == "shrink_fit.k3")
    assert k3.field == "rotational_stiffness_nm_per_rad[0]" and k3.unit == "N m/rad"
    assert shrink.rotational_stiffness_nm_per_rad[0] == pytest.approx(k3.identified, rel=1e-12)


def test_the_campaign_round_trips_through_its_files(tmp_path, fitted):
    _, data, _ = fitted
    back = read_campaign(write_campaign(data, tmp_path / "mb.zip"))
    assert back.campaign == data.campaign
    assert back.campaign.frfs[2].axes_mm == {"x": 100.0, "y": 200.0}
    np.testing.assert_allclose(back.frfs["p1_xx"].receptance, data.frfs["p1_xx"].receptance, rtol=1e-12)


def test_the_campaign_summary_names_each_frfs_axis_positions(fitted):
    from solver.io.campaign import summarize

    _, data, _ = fitted
    assert summarize(data).frfs[2] == "p1_xx: tool x/x, 100 lines, 50-4000 Hz (receptance in frf/p1_xx.csv) at x = 100, y = 200 mm"


@pytest.fixture(scope="module")
def default_fit():
    """The same campaign naming no free parameters."""
    nominal = seed_machine()
    truth = nominal.with_parameters(TRUTH)
    data = multibody_campaign(truth, nominal, *TOOL_TIP, FIT_AT, FREQ, noise=NOISE, seed=3, free=None)
    return truth, data, solve_identification(data, lobe_method=None)


def _measurements(data):
    from solver.dynamics.multibody import MeasuredPointFrf

    return [MeasuredPointFrf(*TOOL_TIP, f.excitation, f.response, np.asarray(data.frfs[f.id].freq),
                             np.asarray(data.frfs[f.id].receptance), {a: v * 1e-3 for a, v in f.axes_mm.items()})
            for f in data.campaign.frfs]


def test_the_default_fits_the_identifiable_subset_of_every_joint_stiffness_and_damping(default_fit):
    from solver.dynamics.multibody import MAX_IDENTIFIABLE, MIN_PIVOT_FRACTION, identifiable_parameters

    _, data, report = default_fit
    # the candidates are every stiffness and damping of every joint
    candidates = data.campaign.free_joint_parameters()
    assert len(candidates) == 7 * 12 and "y_guides.k0" in candidates and "shrink_fit.c5" in candidates
    j = report.joints
    assert j.free_selected == "identifiable subset"
    fitted = [p.name for p in j.parameters]
    # fitted and held split the candidates, each in the candidates' order
    assert sorted(fitted + j.held_at_nominal) == sorted(candidates) and not set(fitted) & set(j.held_at_nominal)
    assert fitted == [k for k in candidates if k in fitted]
    # the fitted ones are those whose pivot is at least 1 % of the largest (21 here, below the cap)
    pivots = identifiable_parameters(seed_machine(), _measurements(data), candidates).pivots
    assert MIN_PIVOT_FRACTION == 1e-2 and len(fitted) == 21 < MAX_IDENTIFIABLE
    assert all(pivots[k] >= MIN_PIVOT_FRACTION for k in fitted)
    assert all(pivots[k] < MIN_PIVOT_FRACTION for k in j.held_at_nominal)
    # every perturbed parameter is among them; what tool-point FRFs in x and y cannot see is not
    # (axial and torsional stiffness of the shrink fit)
    assert set(TRUTH) <= set(fitted)
    assert {"shrink_fit.k2", "shrink_fit.k5", "shrink_fit.c5"} <= set(j.held_at_nominal)
    nominal = seed_machine()
    held = {q["name"]: q for q in json.loads(report.model_dump_json())["joints"]["multibody"]["joints"]}
    assert held["shrink_fit"]["rotational_stiffness_nm_per_rad"][2] == nominal.parameter("shrink_fit.k5")


def test_the_default_fit_converges_to_the_noise_in_few_evaluations(default_fit):
    _, _, report = default_fit
    j = report.joints
    assert j.converged and j.note is None and j.evaluations <= 30
    assert j.final_cost == pytest.approx(NOISE, rel=0.15) and j.initial_cost > 5 * NOISE
    for p in j.parameters:
        assert p.relative_sd is not None, p
        if p.name in TRUTH:
            assert abs(p.identified / TRUTH[p.name] - 1) < 0.05, p
        else:
            # not perturbed: back at the nominal value within the noise
            assert abs(np.log(p.identified / p.nominal)) < 4 * p.relative_sd, p
    assert not any(n.startswith("joints:") for n in report.notes)


def test_the_default_fit_predicts_the_tool_point_modes_at_a_position_not_fitted(default_fit):
    truth, _, report = default_fit
    mb = report.joints.multibody
    at = {"x": 0.15, "y": 0.3}
    got = mb.to_model().modes(mb.tool_body, tuple(v * 1e-3 for v in mb.tool_point_mm), at)
    want = truth.modes(*TOOL_TIP, at)
    flex = lambda m: np.sort(m.omega_n[m.stiffness < 10 * m.stiffness.min()])  # noqa: E731
    assert flex(got).size == flex(want).size >= 2
    np.testing.assert_allclose(flex(got), flex(want), rtol=0.01)


def test_the_evaluation_limit_stops_the_fit_and_says_so(default_fit, monkeypatch):
    from solver.identify.joints import identify_campaign_joints

    _, data, _ = default_fit
    j = identify_campaign_joints(data, max_evaluations=3)
    assert not j.converged and j.evaluations == 3
    assert "stopped at its limit of 3 evaluations" in j.note and "identify.free_joint_parameters" in j.note
    # the report carries the note
    monkeypatch.setattr("solver.identify.joints.MAX_EVALUATIONS", 2)
    report = solve_identification(data, lobe_method=None)
    assert not report.joints.converged
    assert any(n.startswith("joints: the fit of 21 joint parameters stopped at its limit of 2") for n in report.notes)


def test_a_named_fit_is_the_campaigns_and_holds_nothing_else(fitted):
    _, _, report = fitted
    j = report.joints
    assert j.free_selected == "campaign" and j.held_at_nominal == [] and j.converged and j.note is None


def test_pivots_within_a_tenth_of_a_percent_are_kept_together(default_fit):
    from solver.dynamics.multibody import identifiable_parameters

    _, data, _ = default_fit
    meas, candidates = _measurements(data), data.campaign.free_joint_parameters()
    sel = identifiable_parameters(seed_machine(), meas, candidates, max_count=10)
    assert len(sel.free) == 10 and {"spindle_coupling.k0", "spindle_coupling.k1"} <= set(sel.free)
    # a limit of 9 falls between the x and y of the spindle coupling: both are left out
    sel = identifiable_parameters(seed_machine(), meas, candidates, max_count=9)
    assert len(sel.free) == 8 and not {"spindle_coupling.k0", "spindle_coupling.k1"} & set(sel.free)
    # a coarser pivot fraction keeps fewer
    assert identifiable_parameters(seed_machine(), meas, candidates, min_pivot_fraction=0.1).free == [
        "rear_bearing.k3", "rear_bearing.k4", "shrink_fit.k3", "shrink_fit.k4"]


def test_without_positions_there_is_no_joint_fit(fitted):
    _, data, _ = fitted
    c = data.campaign
    plain = c.model_copy(update={"frfs": [f.model_copy(update={"axes_mm": None}) for f in c.frfs]})
    report = solve_identification(type(data)(campaign=plain, frfs=data.frfs), lobe_method=None)
    assert report.joints is None
    assert any(n.startswith("joints: no FRF gives the axis positions") for n in report.notes)


# ------------------------------------------------------------------------------------ bad input
def _bad(tmp_path, fitted, edit) -> str:
    _, data, _ = fitted
    folder = write_campaign(data, tmp_path / "camp")
    doc = json.loads((folder / "campaign.json").read_text())
    edit(doc)
    (folder / "campaign.json").write_text(json.dumps(doc))
    with pytest.raises(CampaignError) as exc:
        read_campaign(folder)
    return str(exc.value)


def test_positions_without_a_multibody_machine_are_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d.update(machine_multibody=None, identify=None))
    assert "frfs[0].axes_mm" in msg and "machine_multibody" in msg


def test_an_unknown_axis_is_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d["frfs"][1]["axes_mm"].update(w=3.0))
    assert "frfs[1].axes_mm.w" in msg


def test_an_axis_the_machine_does_not_move_is_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d["frfs"][1]["axes_mm"].update(z=3.0))
    assert "frfs[1].axes_mm.z" in msg and "expected one of the axes that move machine_multibody (x, y)" in msg


def test_an_unknown_measurement_body_is_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d["frfs"][0].update(body="tailstock", point_mm=[0, 0, 0]))
    assert "frfs[0].body" in msg and "'tailstock'" in msg


def test_an_unknown_joint_is_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d["identify"]["free_joint_parameters"].append("z_guides.k0"))
    assert "identify.free_joint_parameters[6]" in msg and "'z_guides.k0'" in msg


def test_an_unknown_parameter_is_refused(tmp_path, fitted):
    msg = _bad(tmp_path, fitted, lambda d: d["identify"]["free_joint_parameters"].__setitem__(0, "shrink_fit.k6"))
    assert "identify.free_joint_parameters[0]" in msg and "k0-k5" in msg


def test_free_parameters_without_a_multibody_machine_are_refused(tmp_path, fitted):
    def edit(d):
        d["machine_multibody"] = None
        for f in d["frfs"]:
            f["axes_mm"] = None
    msg = _bad(tmp_path, fitted, edit)
    assert "identify.free_joint_parameters" in msg


def test_the_analytical_jacobian_equals_central_differences(fitted):
    from solver.dynamics.multibody import MeasuredPointFrf, joint_residuals

    truth, data, _ = fitted
    nominal = seed_machine()
    freq = np.linspace(100.0, 3500.0, 25)
    meas = [MeasuredPointFrf(*TOOL_TIP, e, r, freq, truth.frf(*TOOL_TIP, freq, pos)[:, "xyz".index(r), "xyz".index(e)],
                             pos) for pos in ({"x": -0.1}, {"x": 0.05, "y": 0.2}) for e, r in (("x", "x"), ("y", "x"))]
    free = list(TRUTH) + ["headstock_mount.c1", "y_guides.k2"]
    x = np.log([nominal.parameter(k) for k in free])
    _, J = joint_residuals(nominal, meas, free, x)
    h = 1e-6
    for q in range(len(free)):
        step = np.zeros(len(free))
        step[q] = h
        fd = (joint_residuals(nominal, meas, free, x + step)[0] - joint_residuals(nominal, meas, free, x - step)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, q], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max() + 1e-12, err_msg=free[q])


def test_the_joint_fit_stops_at_its_evaluation_limit():
    from solver.dynamics.multibody import MeasuredPointFrf, identify_joints
    from solver.errors import InvalidInputError

    nominal = seed_machine()
    truth = nominal.with_parameters(TRUTH)
    freq = np.linspace(100.0, 3500.0, 40)
    meas = [MeasuredPointFrf(*TOOL_TIP, d, d, freq, truth.frf(*TOOL_TIP, freq, pos)[:, i, i], pos)
            for pos in ({"x": -0.1}, {"x": 0.1, "y": 0.2}) for i, d in enumerate("xy")]
    full = identify_joints(nominal, meas, list(TRUTH))
    assert full.converged and full.evaluations < 30 and full.final_cost < 1e-6
    cut = identify_joints(nominal, meas, list(TRUTH), max_evaluations=2)
    assert not cut.converged and cut.evaluations == 2 and cut.final_cost > 100 * full.final_cost
    with pytest.raises(InvalidInputError, match="max_evaluations"):
        identify_joints(nominal, meas, list(TRUTH), max_evaluations=0)
