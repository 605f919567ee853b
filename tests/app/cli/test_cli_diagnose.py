"""``millstab diagnose`` as a user runs it (real process): report, chart, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from solver.io import write_campaign

REPO = Path(__file__).resolve().parents[3]
SEED = REPO / "tests" / "data" / "seed-paper-stability"


def _run(*args):
    return subprocess.run([sys.executable, "-m", "app.cli.main", *args], capture_output=True,
                          text=True, cwd=REPO, timeout=300)


def test_diagnose_seed_campaign_writes_report_and_chart(tmp_path):
    out, page = tmp_path / "report.json", tmp_path / "report.html"
    r = _run("diagnose", str(SEED), "--out", str(out), "--html", str(page))
    assert r.returncode == 0, r.stderr
    doc = json.loads(out.read_text())
    assert doc["format"] == "millstab.diagnosis/1"
    assert doc["selected"][0] == "temperature_softening"
    assert doc["model"]["system"]["cutting"]["temperature_law"]["exponent_b"] > 0
    html = page.read_text()
    assert html.startswith("<!DOCTYPE html>") and "nominal boundary (before)" in html
    assert "temperature_softening" in html and "<script src=\"http" not in html  # plotly.js embedded
    # with --out, one summary line on stderr
    assert r.stderr.strip().splitlines()[-1].startswith("diagnose: mismatch at ")
    assert r.stderr.strip().splitlines()[-1].endswith(f"selected effects: {', '.join(doc['selected'])} -> {out}")


def test_diagnose_zip_to_stdout(tmp_path):
    from solver.io import read_campaign

    target = write_campaign(read_campaign(SEED), tmp_path / "seed.zip")
    r = _run("diagnose", str(target))
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["format"] == "millstab.diagnosis/1"


def test_diagnose_invalid_input_exits_2(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "campaign.json").write_text(json.dumps({"format": "millstab.campaign/1", "cuts": [
        {"id": "c1", "spindle_speed_rpm": -5, "axial_depth_mm": 1.0}]}))
    r = _run("diagnose", str(bad))
    assert r.returncode == 2 and "spindle_speed_rpm" in r.stderr and "Traceback" not in r.stderr
    nomodel = tmp_path / "nomodel"
    nomodel.mkdir()
    (nomodel / "campaign.json").write_text(json.dumps({"format": "millstab.campaign/1", "cuts": [
        {"id": "c1", "spindle_speed_rpm": 16000, "axial_depth_mm": 1.0, "label": "stable"}]}))
    r = _run("diagnose", str(nomodel))
    assert r.returncode == 2 and "model" in r.stderr and "Traceback" not in r.stderr
    r = _run("diagnose", str(SEED), "--margin", "0")
    assert r.returncode == 2 and "--margin" in r.stderr
