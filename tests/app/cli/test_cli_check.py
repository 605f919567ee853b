"""``millstab check``: the CI gate, against the benchmark's analytical minimum limit.

For the full-immersion benchmark the ZOA limit is smallest at 8 k zeta (1 + zeta) / (N K_r) =
0.298 mm; a planned 0.2 mm cut has a margin of at least 1.49 at every speed, a 0.28 mm one of only
1.06 at the speeds of the minimum."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from app.cli.check import Station, gate
from app.cli.main import cli

from _service_kit import benchmark_lobe_request

A_MIN_MM = 8 * 1340049.6 * 0.011 * 1.011 / (2 * 200e6) * 1e3  # 0.298 mm


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture
def lobe_request(tmp_path):
    p = tmp_path / "lobes.json"
    p.write_text(json.dumps(benchmark_lobe_request(count=201)))
    return p


def test_a_cut_with_the_margin_passes(lobe_request, tmp_path):
    out = tmp_path / "verdict.json"
    r = _run("check", lobe_request, "--axial-depth-mm", 0.2, "--min-margin", 1.2, "--method", "zoa", "--out", out)
    assert r.exit_code == 0, r.output
    verdict = json.loads(out.read_text())
    assert verdict["passed"] and len(verdict["stations"]) == 201
    worst = min(s["margin"] for s in verdict["stations"])
    assert worst == pytest.approx(A_MIN_MM / 0.2, rel=3e-3)
    assert "check: all 201 planned cuts are stable with margin 1.2" in r.stderr


def test_a_cut_without_the_margin_fails_with_exit_1(lobe_request):
    r = _run("check", lobe_request, "--axial-depth-mm", 0.28, "--min-margin", 1.2, "--method", "zoa")
    assert r.exit_code == 1, r.output
    fails = [ln for ln in r.stdout.splitlines() if ln.startswith("FAIL")]
    margins = [float(ln.split("margin ")[1].split(" <")[0]) for ln in fails]
    assert fails and all(m < 1.2 for m in margins), fails
    assert min(margins) == pytest.approx(A_MIN_MM / 0.28, rel=3e-3)
    assert "are not stable with margin 1.2 (worst" in r.stderr


@pytest.mark.parametrize(("args", "message"), [
    ([], "give the planned depth with --axial-depth-mm"),
    (["--axial-depth-mm", "0.2", "--min-margin", "0.5"], "--min-margin: got 0.5, expected a ratio from 1 to 100"),
    (["--axial-depth-mm", "0.2", "--method", "fast"], "--method: got 'fast'"),
])
def test_invalid_use_exits_2(lobe_request, args, message):
    r = _run("check", lobe_request, *args)
    assert r.exit_code == 2 and message in r.stderr, r.output


def test_a_station_stable_to_the_depth_searched_passes_only_if_searched_deep_enough():
    deep = Station("s", 10000.0, 1.0, None, 3.0)
    shallow = Station("s", 10000.0, 1.0, None, 1.1)
    [ok], [short] = gate([deep], 1.2), gate([shallow], 1.2)
    assert ok.passed and ok.margin == 3.0
    assert not short.passed and "search deeper" in short.reason
