"""A small recorded campaign for the service's diagnosis tests: nine cuts of the seed paper's
model with force signals simulated in the time domain (a few seconds to diagnose), as a zip."""

from __future__ import annotations

import copy
import json
import time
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


def held_by_a_helper(store, job_id: str, timeout: float = 60) -> tuple[str, str, int]:
    """(the job unit's worker, another worker, the batch it runs) once a worker other than the
    unit's holds one of the job's batches (either store)."""
    deadline = time.monotonic() + timeout
    while True:
        assert time.monotonic() < deadline, "no batch held by a helper"
        units = store.unit_rows(job_id)
        parent = units[0]["claimed_by"] if units else None
        for b in store.batch_rows(job_id):
            if b["state"] == "running" and parent and b["claimed_by"] not in (None, parent):
                return parent, b["claimed_by"], b["id"]
        time.sleep(0.002)


def submit_diagnosis(client, blob: bytes) -> tuple[str, str]:
    """Upload the campaign ``blob`` and submit its diagnosis: the job's id and location."""
    up = client.post("/v1/campaigns", content=blob, headers={"content-type": "application/zip"})
    assert up.status_code == 201, up.text
    r = client.post("/v1/diagnoses", json={"campaign_id": up.json()["id"]})
    assert r.status_code == 202, r.text
    return r.json()["id"], r.headers["location"]
