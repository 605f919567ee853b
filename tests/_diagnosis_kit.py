"""A small recorded campaign for the service's diagnosis tests: nine cuts of the seed paper's
model with force signals simulated in the time domain (a few seconds to diagnose), as a zip."""

from __future__ import annotations

import copy
import json
from pathlib import Path

SEED_CAMPAIGN = Path(__file__).resolve().parent / "data" / "seed-paper-stability" / "campaign.json"


def small_campaign_zip(folder: Path, revolutions: int = 30) -> bytes:
    """The zip of a campaign of nine recorded cuts (three speeds, three depths, stable and
    chattering), written under ``folder``."""
    from solver.diagnose.likelihood import ModelState
    from solver.diagnose.synthetic import grid_cuts, nominal_model, simulated_campaign
    from solver.io.campaign import write_campaign

    m = json.loads(SEED_CAMPAIGN.read_text())["model"]
    nominal = nominal_model(m["system"], m["operation"])
    cuts = grid_cuts([16200.0, 17800.0, 19400.0], [0.5, 1.0, 1.5], "block", prefix="b")
    data = simulated_campaign(nominal, ModelState(copy.deepcopy(m["system"])), cuts, {"block": {}},
                              revolutions=revolutions)
    return write_campaign(data, Path(folder) / f"small-{revolutions}.zip").read_bytes()


def direct_report(zip_bytes: bytes) -> dict:
    """The diagnosis report of the zip run here, serially, without provenance."""
    from solver.api import solve_diagnosis

    return without_provenance(json.loads(solve_diagnosis(zip_bytes).model_dump_json()))


def without_provenance(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "provenance"}


def log_events(path: Path, event: str) -> list[dict]:
    """The JSON log lines of ``event`` in a process's log file."""
    out = []
    for line in Path(path).read_text(errors="replace").splitlines():
        if f'"{event}"' not in line:
            continue
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            continue
        if doc.get("event") == event:
            out.append(doc)
    return out
