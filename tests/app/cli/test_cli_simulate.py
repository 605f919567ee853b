"""``millstab simulate`` end to end: a shipped example, the JSON result, the HTML page, exit codes."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from app.cli.main import cli
from solver import spec

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "simulate_seed_chatter_17800rpm.json"


def test_simulate_writes_a_valid_result_and_page(tmp_path):
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    res = CliRunner().invoke(cli, ["simulate", str(EXAMPLE), "--out", str(out), "--html", str(html)])
    assert res.exit_code == 0, res.output
    result = spec.SimulationResult.model_validate_json(out.read_text())
    assert result.format == "millstab.simulation-result/1"
    assert not result.stable and result.indicators.sims_ratio > 0.10
    assert set(result.signals) >= {"Fx_N", "Fy_N", "chip_thickness_mm"}
    assert len(result.signals["Fx_N"]) == len(result.signals["Fy_N"]) > 1000
    page = html.read_text()
    assert page.startswith("<!DOCTYPE html>") and "Force spectrum" in page and "Machined walls" in page
    assert "<title>Simulation at 17800 rpm" in page and "Verdict: <b>chatter" in page
    # with --out, one summary line on stderr
    from app.cli.summary import simulation_summary

    line = simulation_summary(json.loads(out.read_text()))
    assert line.startswith("simulate at 17800 rpm, 2 mm deep: chatter at ")
    assert res.stderr.strip().splitlines()[-1] == f"{line} -> {out}"


def test_simulate_rejects_bad_input_with_exit_2(tmp_path):
    req = json.loads(EXAMPLE.read_text())
    req["axial_depth_mm"] = -1.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(req))
    res = CliRunner().invoke(cli, ["simulate", str(bad)])
    assert res.exit_code == 2
    assert "axial_depth_mm" in res.output


def test_simulate_of_a_diverging_cut_exits_0_with_a_note(tmp_path):
    req = json.loads(EXAMPLE.read_text())
    req["system"]["tool"]["flutes"] = 8
    req["axial_depth_mm"] = 500.0  # a thousand times the stability limit
    req["revolutions"] = 40
    path, out, html = tmp_path / "deep.json", tmp_path / "r.json", tmp_path / "r.html"
    path.write_text(json.dumps(req))
    res = CliRunner().invoke(cli, ["simulate", str(path), "--out", str(out), "--html", str(html)])
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert "NaN" not in text and "Infinity" not in text
    result = spec.SimulationResult.model_validate_json(text)
    assert result.stable is False and result.diverged_at_s is not None
    assert "diverged" in result.note
    assert "note: the simulated response diverged" in res.stderr
    page = html.read_text()
    assert "Force spectrum (diverged" in page and "diverged at" in page
