"""``POST /v1/simulations`` with a ``toolpath``: the job runs the pass on the workers, its result
has the per-update indicators and its charts the one over the tool's position; a bad path is a
422 naming the field and nothing is queued."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.anyio

EXAMPLE = Path(__file__).resolve().parents[3] / "app" / "examples" / "simulate_wall_pass.json"


async def test_simulation_along_a_pass_job(client):
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    body["revolutions"] = 80
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    deadline = time.monotonic() + 180
    while (job := (await client.get(loc)).json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline, job
        await asyncio.sleep(0.1)
    assert job["state"] == "succeeded", job
    result = (await client.get(f"{loc}/result")).json()
    assert [s["end_revolution"] for s in result["path_segments"]] == [20, 40, 60, 80]
    chart = await client.get(f"{loc}/chart", params={"figure": "path"})
    assert chart.status_code == 200 and chart.json()["data"]


async def test_bad_path_is_422_naming_the_field_and_nothing_is_queued(client):
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    body["toolpath"]["passes"][0]["to_mm"] = [60, 0]  # beyond the 80 mm wall's end
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 422 and "toolpath.passes[0].to_mm" in r.text
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    body["system"]["workpiece"] = {"modes": []}
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 422 and "system.workpiece" in r.text
    body = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    modes = body["system"]["machine"]["modes"]
    body["toolpath"]["machine"] = {"positions": [{"axes_mm": {"x": -10.0}, "modes": modes},
                                                 {"axes_mm": {"x": 20.0}, "modes": modes}]}
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 422 and "toolpath.machine.positions" in r.text
    assert (await client.get("/v1/jobs")).json()["total"] == 0
