"""A simulation job whose cut diverges succeeds with an unstable result and a note, served with
its charts, through real embedded workers."""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.anyio

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"


def finite_numbers(obj) -> bool:
    if isinstance(obj, dict):
        return all(finite_numbers(v) for v in obj.values())
    if isinstance(obj, list):
        return all(finite_numbers(v) for v in obj)
    return math.isfinite(obj) if isinstance(obj, float) else True


async def test_diverging_simulation_job_is_an_unstable_result_with_a_note(client):
    body = json.loads((EXAMPLES / "simulate_seed_chatter_17800rpm.json").read_text())
    body["system"]["tool"]["flutes"] = 8
    body["axial_depth_mm"] = 500.0  # a thousand times the stability limit
    body["revolutions"] = 40
    r = await client.post("/v1/simulations", json=body)
    assert r.status_code == 202, r.text
    loc = r.headers["location"]
    deadline = time.monotonic() + 90
    while (job := (await client.get(loc)).json())["state"] in ("queued", "running"):
        assert time.monotonic() < deadline, job
        await asyncio.sleep(0.05)
    assert job["state"] == "succeeded", job
    raw = await client.get(f"{loc}/result")
    assert "NaN" not in raw.text and "Infinity" not in raw.text
    result = raw.json()
    assert result["stable"] is False and "diverged" in result["note"]
    assert 0 < result["diverged_at_s"] < 40 * 60 / 17800
    assert finite_numbers(result)
    assert result["provenance"]["request_sha256"]
    chart = await client.get(f"{loc}/chart")
    assert chart.status_code == 200
    assert "diverged" in chart.json()["layout"]["title"]["text"]
    names = chart.headers["x-chart-figures"].split(",")
    assert "surface" not in names
    for name in names:
        fig = await client.get(f"{loc}/chart", params={"figure": name})
        assert fig.status_code == 200, name
