"""``millstab campaign check`` and ``millstab identify`` as a user runs them (real process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.identify.synthetic import SyntheticCut, SyntheticTruth, make_campaign
from solver.io import write_campaign
from solver.model import ModalSet

REPO = Path(__file__).resolve().parents[3]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "app.cli.main", *args], capture_output=True,
                          text=True, cwd=REPO, timeout=300)


def _campaign(tmp_path):
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = (SyntheticCut("a", 16200, 1.0, 0.1), SyntheticCut("b", 16200, 1.0, 0.2, file_format="tdms"),
            SyntheticCut("c", 17800, 2.5, 0.2, label="chatter", chatter_frequency_hz=2790.0, chatter_amplitude_n=40.0))
    truth = SyntheticTruth(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]), cuts=cuts,
                           frf_pairs=(("x", "x"),), revolutions=20)
    return write_campaign(make_campaign(truth), tmp_path / "camp.zip")


def test_check_prints_summary(tmp_path):
    p = _run("campaign", "check", str(_campaign(tmp_path)))
    assert p.returncode == 0, p.stderr
    assert "cuts: 3 (stable 2, chatter 1, unknown 0); with signals: 3" in p.stdout
    assert "Fx_N (3 cuts)" in p.stdout and "tcp_xx" in p.stdout


def test_check_lists_every_problem_with_exit_2(tmp_path):
    camp = tmp_path / "bad"
    camp.mkdir()
    (camp / "campaign.json").write_text(json.dumps({
        "format": "millstab.campaign/1",
        "cuts": [{"id": "a", "spindle_speed_rpm": -1, "axial_depth_mm": 1,
                  "signals": {"file": "x.csv", "sample_rate_hz": 0}}],
    }))
    p = _run("campaign", "check", str(camp))
    assert p.returncode == 2
    assert "cuts[0].spindle_speed_rpm" in p.stderr and "cuts[0].signals.sample_rate_hz" in p.stderr
    assert "Traceback" not in p.stderr


def test_check_lists_cross_references_with_the_schema_problems(tmp_path):
    camp = tmp_path / "bad"
    camp.mkdir()
    cut = {"spindle_speed_rpm": 8000, "axial_depth_mm": 1}
    (camp / "campaign.json").write_text(json.dumps({
        "format": "millstab.campaign/1",
        "cuts": [{"id": "a", **cut, "workpiece": "thin_wall"}, {"id": "a", **cut, "axial_depth_mm": -2}],
    }))
    p = _run("campaign", "check", str(camp))
    assert p.returncode == 2
    # the schema problem, the duplicate id and the unknown workpiece, in one check
    assert "cuts[1].axial_depth_mm" in p.stderr
    assert "duplicate id 'a' (also cuts[0])" in p.stderr
    assert "got 'thin_wall', expected one of the workpieces (none defined)" in p.stderr
    assert "3 problem(s)" in p.stderr


def test_identify_with_out_prints_one_summary_line(tmp_path):
    out = tmp_path / "report.json"
    p = _run("identify", str(_campaign(tmp_path)), "--out", str(out), "--lobe-method", "none")
    assert p.returncode == 0, p.stderr
    [line] = [ln for ln in p.stderr.splitlines() if ln.startswith("identify:")]
    assert line.endswith(f"-> {out}") and "modes" in line and "Kt" in line


def test_check_the_bundled_seed_paper_campaign():
    p = _run("campaign", "check", str(REPO / "tests" / "data" / "seed-paper-stability"))
    assert p.returncode == 0 and "cuts: 104 (stable 82, chatter 22" in p.stdout


def test_identify_writes_report_and_page(tmp_path):
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    p = _run("identify", str(_campaign(tmp_path)), "--out", str(out), "--html", str(html))
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.read_text())
    assert rep["format"] == "millstab.identification/1"
    assert abs(rep["machine"]["modes"][0]["frequency_hz"] - 2834.0) < 14  # 0.5 %
    assert {c["id"]: c["label"] for c in rep["cuts"]} == {"a": "stable", "b": "stable", "c": "chatter"}
    assert rep["cutting"]["cuts_used"] == ["a", "b"]
    page = html.read_text()
    assert "Stability chart, identified model" in page and "Tool-point FRF" in page
    assert "<title>Identification: " in page and "<header><h1>millstab</h1>" in page
    assert "edge terms 0 (not identified by the cuts)" in page
    # the identified model's boundary over the cuts' speeds, the cuts judged against it
    ps = rep["predicted_stability"]
    assert ps["model"] == "identified" and ps["method"] == "zoa" and "machine.modes" in ps["identified"]
    speeds = [p["spindle_speed_rpm"] for p in ps["boundaries"][0]["lobes"]["boundary"]]
    assert speeds[0] == 16200 and speeds[-1] == 17800
    assert {c["id"] for c in ps["cuts"]} == {"a", "b", "c"}
    assert "boundary (zoa)" in page and "nominal model boundary" in page


def test_identify_without_prediction(tmp_path):
    out = tmp_path / "r.json"
    p = _run("identify", str(_campaign(tmp_path)), "--out", str(out), "--lobe-method", "none")
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.read_text())
    assert rep["predicted_stability"] is None and rep["cuts"]
    bad = _run("identify", str(_campaign(tmp_path)), "--lobe-method", "nope")
    assert bad.returncode == 2 and "--lobe-method" in bad.stderr and "Traceback" not in bad.stderr


def test_identify_invalid_campaign_exit_2(tmp_path):
    p = _run("identify", str(tmp_path / "missing"))
    assert p.returncode == 2 and "no such folder" in p.stderr


def test_identify_reports_the_edge_term_decision(tmp_path):
    # stable cuts at four feeds and two depths with edge forces of 20 and 15 N/mm: the nested-model
    # test finds them, and the intervals hold the truth
    modes = ModalSet(2 * np.pi * np.array([2834.0]), np.array([0.03]), np.array([1e7]), np.eye(3)[:1])
    cuts = tuple(SyntheticCut(f"s{i}", 16200, d, f) for i, (d, f) in enumerate(
        (d, f) for d in (1.0, 1.5) for f in (0.05, 0.1, 0.15, 0.2)))
    truth = SyntheticTruth(modes=modes, coefficients=np.array([796e6, 168e6, 0, 20e3, 15e3, 0]), cuts=cuts,
                           frf_pairs=(("x", "x"),), revolutions=20)
    path = write_campaign(make_campaign(truth), tmp_path / "edges.zip")
    out = tmp_path / "r.json"
    p = _run("identify", str(path), "--out", str(out), "--lobe-method", "none")
    assert p.returncode == 0, p.stderr
    c = json.loads(out.read_text())["cutting"]
    assert c["edge_terms_identified"] is True and c["edge_test_p_value"] < 0.01
    for name, true in (("kt_n_per_mm2", 796.0), ("kr_n_per_mm2", 168.0), ("kte_n_per_mm", 20.0), ("kre_n_per_mm", 15.0)):
        lo, hi = c["intervals_95"][name]
        assert lo <= true <= hi, name


def test_identify_holds_unidentified_edge_terms_at_zero(tmp_path):
    out = tmp_path / "r.json"
    p = _run("identify", str(_campaign(tmp_path)), "--out", str(out), "--lobe-method", "none")
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.read_text())
    c = rep["cutting"]
    # two stable cuts: six mean forces cannot test six coefficients
    assert c["edge_terms_identified"] is False and c["kte_n_per_mm"] == 0.0
    assert c["intervals_95"]["kte_n_per_mm"] == [0.0, 0.0]
    assert any("edge terms held at zero" in n for n in rep["notes"])


def _multibody_campaign(tmp_path, named=True):
    from solver.dynamics.multibody import TOOL_TIP, seed_machine
    from solver.identify.synthetic import multibody_campaign

    truth = {"shrink_fit.k3": 1.8e4, "shrink_fit.k4": 1.3e4}
    nominal = seed_machine()
    data = multibody_campaign(nominal.with_parameters(truth), nominal, *TOOL_TIP,
                              [{"x": -100.0, "y": 0.0}, {"x": 100.0, "y": 200.0}], np.linspace(1500, 4000, 60),
                              noise=0.02, free=list(truth) if named else None)
    return write_campaign(data, tmp_path / "mb"), truth


def test_identify_fits_the_joints_of_a_multibody_campaign(tmp_path):
    camp, truth = _multibody_campaign(tmp_path)
    out = tmp_path / "report.json"
    p = _run("identify", str(camp), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "2 joint parameters" in p.stderr
    joints = json.loads(out.read_text())["joints"]
    got = {q["name"]: q["identified"] for q in joints["parameters"]}
    assert got == pytest.approx(truth, rel=0.05)
    assert joints["multibody"]["tool_body"] == "cutter"


def test_identify_fits_the_identifiable_joints_when_the_campaign_names_none(tmp_path):
    camp, truth = _multibody_campaign(tmp_path, named=False)
    out = tmp_path / "report.json"
    p = _run("identify", str(camp), "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "10 of 84 joint parameters" in p.stderr and "not converged" not in p.stderr
    joints = json.loads(out.read_text())["joints"]
    assert joints["free_selected"] == "identifiable subset" and joints["converged"] and len(joints["held_at_nominal"]) == 74
    got = {q["name"]: q["identified"] for q in joints["parameters"] if q["name"] in truth}
    assert got == pytest.approx(truth, rel=0.05)
    assert joints["final_cost"] == pytest.approx(0.02, rel=0.2)


def test_identify_refuses_joint_parameters_of_no_joint_with_exit_2(tmp_path):
    camp, _ = _multibody_campaign(tmp_path)
    doc = json.loads((camp / "campaign.json").read_text())
    doc["identify"]["free_joint_parameters"] = ["spindle.k3"]
    (camp / "campaign.json").write_text(json.dumps(doc))
    p = _run("identify", str(camp))
    assert p.returncode == 2 and "identify.free_joint_parameters[0]" in p.stderr and "Traceback" not in p.stderr
