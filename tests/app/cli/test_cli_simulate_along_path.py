"""``millstab simulate`` along a pass (a request with a ``toolpath``): the per-update indicators in
the result, the chart over the tool's position, and bad paths refused with exit 2."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from app.cli.main import cli
from solver import spec

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "simulate_wall_pass.json"


def _request(**top) -> dict:
    req = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    req.update(top)
    return req


def test_simulate_along_a_pass_writes_segments_and_the_path_chart(tmp_path):
    src, out, html = tmp_path / "req.json", tmp_path / "r.json", tmp_path / "r.html"
    src.write_text(json.dumps(_request(revolutions=120)), encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(src), "--out", str(out), "--html", str(html)])
    assert res.exit_code == 0, res.output
    result = spec.SimulationResult.model_validate_json(out.read_text())
    assert [s.start_revolution for s in result.path_segments] == list(range(0, 120, 20))
    assert all(s.workpiece_modes for s in result.path_segments)
    assert "along the pass" in res.output
    page = html.read_text()
    assert "Along the pass: chatter indicator" in page


def test_bad_paths_exit_2_naming_the_field(tmp_path):
    req = _request()
    req["toolpath"]["passes"][0]["radial_depth_mm"] = 3.0  # the whole wall
    req["operation"]["radial_depth_mm"] = 3.0
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(req), encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(src)])
    assert res.exit_code == 2
    assert "toolpath.passes[0].radial_depth_mm" in res.output
    src.write_text(json.dumps(_request(revolutions=1000)), encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(src)])
    assert res.exit_code == 2 and "revolutions" in res.output


def test_check_refuses_a_simulation_along_a_pass(tmp_path):
    src = tmp_path / "req.json"
    src.write_text(EXAMPLE.read_text(encoding="utf-8"), encoding="utf-8")
    res = CliRunner().invoke(cli, ["check", str(src)])
    assert res.exit_code == 2 and "millstab atlas" in res.output


def test_machine_positions_that_miss_the_pass_exit_2_naming_the_field(tmp_path):
    req = _request()
    modes = req["system"]["machine"]["modes"]
    req["toolpath"]["machine"] = {"positions": [{"axes_mm": {"x": 10.0}, "modes": modes},
                                                {"axes_mm": {"x": 40.0}, "modes": modes}]}
    src = tmp_path / "bad.json"
    src.write_text(json.dumps(req), encoding="utf-8")
    res = CliRunner().invoke(cli, ["simulate", str(src)])
    assert res.exit_code == 2
    assert "toolpath.machine.positions" in res.output and "reaches x = 0 mm" in res.output
