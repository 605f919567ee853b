"""``millstab check``: the CI gate, against the benchmark's analytical minimum limit.

For the full-immersion benchmark the ZOA limit is smallest at 8 k zeta (1 + zeta) / (N K_r) =
0.298 mm; a planned 0.2 mm cut has a margin of at least 1.49 at every speed, a 0.28 mm one of only
1.06 at the speeds of the minimum."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from app.cli.check import Station, gate, stations_from_atlas
from app.cli.main import cli

from _atlas_kit import atlas_request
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


# -------------------------------------------------------------------------------- atlas plans
def _atlas_result(limits_mm: list[list[float | None]], best_rpm: list[float], planned_mm: float = 2.0) -> dict:
    """An atlas result of one station per pass, lobes at 8000 and 12000 rpm."""
    speeds = [8000.0, 12000.0]
    stations = [{"pass": p, "index": 0, "position_mm": [-60.0 + 120 * p, 0.0, 0.0], "planned_depth_mm": planned_mm,
                 "lobes": {"boundary": [{"spindle_speed_rpm": n, "axial_depth_limit_mm": a}
                                        for n, a in zip(speeds, limits)]}}
                for p, limits in enumerate(limits_mm)]
    passes = [{"pass": p, "best_speed_rpm": n, "margin": 0.0} for p, n in enumerate(best_rpm)]
    return {"stations": stations, "passes": passes, "spindle_speed_rpm": speeds, "max_axial_depth_mm": 10.0}


def test_atlas_stations_are_checked_at_the_best_speed_of_their_pass_or_at_the_planned_one():
    result = _atlas_result([[1.0, 3.0], [None, 2.2]], best_rpm=[12000.0, 8000.0])
    at_best = stations_from_atlas(result)
    assert [(s.spindle_speed_rpm, s.limit_mm) for s in at_best] == [(12000.0, 3.0), (8000.0, None)]
    assert [v.passed for v in gate(at_best, 1.2)] == [True, True]  # 3 / 2 and at least 10 / 2
    at_8000 = stations_from_atlas(result, 8100.0)  # the nearest speed of the lobes
    assert [(s.spindle_speed_rpm, s.limit_mm) for s in at_8000] == [(8000.0, 1.0), (8000.0, None)]
    verdicts = gate(at_8000, 1.2)
    assert [v.passed for v in verdicts] == [False, True] and verdicts[0].margin == 0.5
    assert at_8000[0].name == "pass 0 station 0 (x -60, y 0 mm) at 8000 rpm"


def test_an_atlas_plan_fails_with_exit_1_at_each_station_it_does_not_keep_stable(tmp_path):
    # the example wall, 40 mm deep passes: its limits are a few mm (docs/spec/atlas.md), so no
    # station is stable at the planned depth
    req = tmp_path / "atlas.json"
    req.write_text(json.dumps(atlas_request(stations_per_pass=2, count=4)))
    out = tmp_path / "verdict.json"
    r = _run("check", req, "--min-margin", 1.2, "--spindle-speed-rpm", 12000, "--out", out)
    assert r.exit_code == 1, r.output
    verdict = json.loads(out.read_text())
    stations = verdict["stations"]
    assert not verdict["passed"] and len(stations) == 4
    assert [s["name"].split(" at ")[0] for s in stations] == [
        "pass 0 station 0 (x -60, y 0 mm)", "pass 0 station 1 (x 60, y 0 mm)",
        "pass 1 station 0 (x 60, y 0 mm)", "pass 1 station 1 (x -60, y 0 mm)"]
    for s in stations:
        assert s["spindle_speed_rpm"] == 12000.0 and s["axial_depth_mm"] == 40.0
        assert s["limit_mm"] is not None and s["margin"] == pytest.approx(s["limit_mm"] / 40.0)
        assert not s["passed"]
    assert "check: 4 of 4 planned cuts are not stable with margin 1.2" in r.stderr
    assert r.stdout.count("FAIL  pass ") == 4


@pytest.mark.parametrize(("request_kind", "args", "message"), [
    ("atlas", ["--axial-depth-mm", "2"], "--axial-depth-mm: an atlas request plans the depth of each pass"),
    ("lobes", ["--axial-depth-mm", "2", "--spindle-speed-rpm", "9000"],
     "--spindle-speed-rpm: only an atlas request takes the planned speed"),
])
def test_invalid_atlas_use_exits_2(tmp_path, request_kind, args, message):
    req = tmp_path / "req.json"
    req.write_text(json.dumps(atlas_request() if request_kind == "atlas" else benchmark_lobe_request(count=3)))
    r = _run("check", req, *args)
    assert r.exit_code == 2 and message in r.stderr, r.output
