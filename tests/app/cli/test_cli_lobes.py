"""``millstab lobes`` as a user runs it: the result format, the chart page, exit codes, messages."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from app.cli.main import cli
from solver import spec

from _service_kit import benchmark_lobe_request

REPO = Path(__file__).resolve().parents[3]
EXAMPLES = REPO / "app" / "examples"

REQUEST = benchmark_lobe_request(count=201)  # the reference benchmark, slotting, zoa


def _write(tmp_path, data, name="req.json"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return p


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_valid_request_writes_a_valid_result_and_a_chart(tmp_path):
    out, html = tmp_path / "res.json", tmp_path / "chart.html"
    r = _run("lobes", _write(tmp_path, REQUEST), "--out", out, "--html", html)
    assert r.exit_code == 0, r.output
    result = spec.LobeResult.model_validate_json(out.read_text(encoding="utf-8"))
    assert result.format == "millstab.lobes-result/1" and result.method == "zoa"
    assert len(result.boundary) == 201
    depths = [p.axial_depth_limit_mm for p in result.boundary]
    # full-immersion benchmark: the ZOA minimum is 8 k zeta (1 + zeta) / (N K_r) = 0.298 mm
    assert min(d for d in depths if d is not None) == pytest.approx(0.2980, rel=2e-3)
    assert all(p.bifurcation == "hopf" for p in result.boundary if p.axial_depth_limit_mm is not None)
    page = html.read_text(encoding="utf-8")
    assert page.startswith("<!DOCTYPE html>") and "Plotly.newPlot" in page and "boundary (zoa)" in page
    # a titled page in the dashboard's look (its style sheet and header bar)
    assert "<title>Stability lobes - millstab</title>" in page and "<header><h1>millstab</h1>" in page
    assert "font-family: system-ui" in page


def test_result_goes_to_stdout_without_out(tmp_path):
    r = _run("lobes", _write(tmp_path, {**REQUEST, "spindle_speed_rpm": {"start": 9000, "stop": 10000, "count": 3}}))
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert [p["spindle_speed_rpm"] for p in data["boundary"]] == [9000.0, 9500.0, 10000.0]


def _mutate(path, value):
    data = json.loads(json.dumps(REQUEST))
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return data


@pytest.mark.parametrize("data, fragment", [
    (_mutate(("system", "machine", "modes", 0, "damping_ratio"), 1.5), "system.machine.modes.0.damping_ratio"),
    (_mutate(("system", "tool", "teeth"), 2), "system.tool.teeth"),
    (_mutate(("operation", "radial_depth_mm"), 12.0), "operation.radial_depth_mm"),
    (_mutate(("method",), "guess"), "method"),
    (_mutate(("harmonics",), -2), "harmonics"),
    ('{"system": {', "not valid JSON"),
])
def test_invalid_request_exits_2_naming_the_field(tmp_path, data, fragment):
    r = _run("lobes", _write(tmp_path, data), "--out", tmp_path / "res.json")
    assert r.exit_code == 2, r.output
    assert fragment in r.stderr
    assert "Traceback" not in r.output
    assert not (tmp_path / "res.json").exists()


def test_missing_file_exits_2(tmp_path):
    r = _run("lobes", tmp_path / "nope.json")
    assert r.exit_code == 2 and "cannot read" in r.stderr


def test_real_process_with_progress_bar_on_stderr(tmp_path):
    # multifrequency on 120 speeds lasts over a second: the bar appears on stderr, JSON on stdout
    req = {**REQUEST, "method": "multifrequency", "operation": {**REQUEST["operation"], "radial_depth_mm": 0.5},
           "spindle_speed_rpm": {"start": 12000, "stop": 25000, "count": 120}}
    proc = subprocess.run([sys.executable, "-m", "app.cli.main", "lobes", str(_write(tmp_path, req))],
                          capture_output=True, text=True, cwd=REPO, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "lobes [" in proc.stderr and "100%" in proc.stderr
    result = spec.LobeResult.model_validate_json(proc.stdout)
    assert {p.bifurcation for p in result.boundary} >= {"flip", "hopf"}


@pytest.mark.parametrize("path", sorted(EXAMPLES.glob("lobes_*.json")), ids=lambda p: p.name)
def test_every_lobe_example_runs_and_gives_a_sane_boundary(tmp_path, path):
    out = tmp_path / "res.json"
    r = _run("lobes", path, "--out", out, "--html", tmp_path / "chart.html")
    assert r.exit_code == 0, r.output
    req = spec.LobeRequest.model_validate_json(path.read_text(encoding="utf-8"))
    result = spec.LobeResult.model_validate_json(out.read_text(encoding="utf-8"))
    assert result.method == req.method
    assert [p.spindle_speed_rpm for p in result.boundary] == pytest.approx(req.spindle_speed_rpm.values().tolist())
    depths = [p.axial_depth_limit_mm for p in result.boundary if p.axial_depth_limit_mm is not None]
    # sane: a limit at most speeds, inside (0, max], with a chatter frequency near the modes
    assert len(depths) >= 0.5 * len(result.boundary)
    assert all(0 < d <= req.max_axial_depth_mm for d in depths)
    modes = [m.frequency_hz for m in req.system.machine.modes]
    for p in result.boundary:
        if p.axial_depth_limit_mm is not None:
            assert 0.5 * min(modes) < p.chatter_frequency_hz < 2.0 * max(modes)
    assert max(depths) > 1.5 * min(depths)  # lobes, not a flat line
