"""What every command prints besides its result: a summary line with ``--out``, clean help,
messages naming the real field."""

from __future__ import annotations

import json
import re

import pytest
from typer.testing import CliRunner

from app.cli.main import cli

from _service_kit import benchmark_lobe_request


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _write(tmp_path, data, name="req.json"):
    p = tmp_path / name
    p.write_text(json.dumps(data), encoding="utf-8")
    return p


def test_lobes_with_out_prints_the_minimum_and_its_speed(tmp_path):
    out = tmp_path / "res.json"
    r = _run("lobes", _write(tmp_path, benchmark_lobe_request(count=201)), "--out", out)
    assert r.exit_code == 0, r.output
    assert r.stdout == ""
    line = r.stderr.strip().splitlines()[-1]  # after the progress bar, if the work lasted
    result = json.loads(out.read_text())
    low = min((p for p in result["boundary"] if p["axial_depth_limit_mm"] is not None),
              key=lambda p: p["axial_depth_limit_mm"])
    assert line.startswith("lobes (zoa, 201 speeds): minimum depth limit 0.298 mm at ")
    assert f"at {low['spindle_speed_rpm']:.0f} rpm" in line and line.endswith(f"-> {out}")


def test_lobes_stable_everywhere_says_so(tmp_path):
    req = benchmark_lobe_request(count=5) | {"max_axial_depth_mm": 0.1}
    r = _run("lobes", _write(tmp_path, req), "--out", tmp_path / "r.json")
    assert "stable up to the maximum depth at every speed" in r.stderr


def test_without_out_the_result_is_alone_on_stdout(tmp_path):
    r = _run("lobes", _write(tmp_path, benchmark_lobe_request(count=3)))
    assert r.exit_code == 0 and json.loads(r.stdout)["format"] == "millstab.lobes-result/1"
    assert "minimum depth limit" not in r.stderr


@pytest.mark.parametrize("command", [[], ["lobes"], ["simulate"], ["identify"], ["diagnose"], ["campaign", "check"],
                                     ["check"]])
def test_help_lists_no_type_for_help(command):
    r = _run(*command, "--help")
    assert r.exit_code == 0, r.output
    assert re.search(r"--help\s+Show this message", r.stdout), r.stdout
    assert "<bool>" not in r.stdout and "BOOLEAN" not in r.stdout


def test_cli_message_names_the_cross_field(tmp_path):
    req = benchmark_lobe_request(count=3)
    req["operation"]["radial_depth_mm"] = 12.0
    r = _run("lobes", _write(tmp_path, req))
    assert r.exit_code == 2
    assert "operation.radial_depth_mm: got 12.0, expected at most the tool diameter (10.0)\n" in r.stderr
    assert "(body)" not in r.stderr and "(document)" not in r.stderr


def test_cli_message_has_no_union_branches_or_type_names(tmp_path):
    req = benchmark_lobe_request(count=3)
    req["system"]["machine"]["modes"][0]["direction"] = "q"
    del req["system"]["tool"]
    r = _run("lobes", _write(tmp_path, req))
    assert r.exit_code == 2
    assert "system.machine.modes.0.direction: Input should be 'x', 'y' or 'z', or a valid list (got \"q\")" in r.stderr
    assert "system.tool: Field required\n" in r.stderr
    assert "literal[" not in r.stderr and "(got dict)" not in r.stderr


def test_progress_bar_keeps_drawing_between_reports(capsys):
    import time

    from app.cli.common import ProgressBar

    bar = ProgressBar("identify", delay_s=0.0, redraw_s=0.05)
    bar(0.3)
    time.sleep(0.4)  # a long step without a progress report
    bar.close()
    err = capsys.readouterr().err
    frames = [f for f in err.split("\r") if f]
    assert len(frames) >= 3 and all(f.startswith("identify [#########") and " 30%" in f for f in frames)
    assert err.endswith("\n")
    time.sleep(0.15)
    assert capsys.readouterr().err == ""  # nothing drawn once closed


def test_progress_bar_stays_silent_for_quick_work(capsys):
    from app.cli.common import ProgressBar

    bar = ProgressBar("lobes", delay_s=1.0, redraw_s=0.05)
    bar(1.0)
    bar.close()
    assert capsys.readouterr().err == ""


def test_identify_summary_counts_the_predicted_labels():
    from app.cli.summary import identification_summary

    report = {"machine": None, "cutting": None, "agreement": None,
              "predicted_stability": {"model": "nominal", "method": "zoa",
                                      "agreement": {"agree": 87, "labelled": 104}}}
    assert identification_summary(report) == "identify: the nominal model (zoa) predicts 87 of 104 labelled cuts"
    assert identification_summary({}) == "identify: nothing identified (see the report's notes)"


@pytest.mark.parametrize(("command", "path", "field"), [
    ("lobes", ("system", "tool", "flutes"), "system.tool.flutes"),
    ("lobes", ("max_axial_depth_mm",), "max_axial_depth_mm"),
    ("simulate", ("axial_depth_mm",), "axial_depth_mm"),
    ("simulate", ("spindle_speed_rpm",), "spindle_speed_rpm"),
])
def test_a_boolean_for_a_number_exits_2_naming_the_field(tmp_path, command, path, field):
    req = benchmark_lobe_request(count=3)
    if command == "simulate":
        req = {"system": req["system"], "operation": req["operation"], "spindle_speed_rpm": 8000.0,
               "axial_depth_mm": 0.5, "revolutions": 4}
    node = req
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = True
    r = _run(command, _write(tmp_path, req))
    assert r.exit_code == 2, r.output
    assert f"{field}: Input should be a number, not a boolean (got true)\n" in r.stderr
    assert r.stdout == ""


def test_an_unknown_workpiece_kind_is_named_at_its_field_without_python_names(tmp_path):
    req = benchmark_lobe_request(count=3)
    req["system"]["workpiece"] = {"geometry": {"kind": "wall", "length_mm": 120}}
    r = _run("lobes", _write(tmp_path, req))
    assert r.exit_code == 2, r.output
    assert "system.workpiece.geometry.kind: Input should be 't_bar', 'block' or 'mesh' (got \"wall\")\n" in r.stderr
    assert "_geometry_kind" not in r.stderr and "tag" not in r.stderr
