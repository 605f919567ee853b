"""``millstab atlas`` as a user runs it: the result format, the chart page, exit codes, messages."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from app.cli.main import cli
from solver.atlas.spec import AtlasResult

from _atlas_kit import atlas_request


def _write(tmp_path, data, name="req.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data), encoding="utf-8")
    return p


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_atlas_writes_its_result_and_chart(tmp_path):
    out, html = tmp_path / "atlas.json", tmp_path / "atlas.html"
    r = _run("atlas", _write(tmp_path, atlas_request(count=6)), "--out", out, "--html", html)
    assert r.exit_code == 0, r.output
    raw = json.loads(out.read_text(encoding="utf-8"))
    assert raw["format"] == "millstab.atlas-result/1"
    assert [s["pass"] for s in raw["stations"]] == [0, 0, 0, 1, 1, 1]
    result = AtlasResult.model_validate(raw)
    assert len(result.stations[0].lobes.boundary) == 6
    # with --out, one summary line on stderr: the best speed of each pass
    best = [f"pass {p.pass_} best at {p.best_speed_rpm:.0f} rpm (margin {p.margin:.2f})" for p in result.passes]
    assert f"atlas (6 stations, 6 speeds): {'; '.join(best)}" in r.stderr
    page = html.read_text(encoding="utf-8")
    assert "Stability atlas along the tool path" in page and "limit = planned depth" in page
    assert "<title>Stability atlas - millstab</title>" in page and "<header><h1>millstab</h1>" in page


def test_bad_atlas_requests_exit_2_naming_the_field(tmp_path):
    cases = []
    bad = atlas_request()
    bad["toolpath"]["passes"][1]["from_mm"] = [80, 0]
    cases.append((bad, "toolpath.passes[1].from_mm"))
    bad = atlas_request()
    bad["toolpath"]["passes"][0]["radial_depth_mm"] = 3.0
    cases.append((bad, "toolpath.passes[0].radial_depth_mm"))
    bad = atlas_request()
    bad["toolpath"]["passes"] = []
    cases.append((bad, "toolpath.passes"))
    for data, field in cases:
        r = _run("atlas", _write(tmp_path, data))
        assert r.exit_code == 2, r.output
        assert field in r.output
