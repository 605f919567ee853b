"""``POST /v1/atlases``: chunked by station over the workers, merged into the direct result; bad
paths refused with 422 naming the field and nothing queued."""

from __future__ import annotations

import asyncio
import json
import time

import pytest

from solver.atlas.core import solve_atlas
from solver.atlas.spec import AtlasRequest, AtlasResult

from _atlas_kit import atlas_request

pytestmark = pytest.mark.anyio


async def _wait(client, location, timeout=120.0):
    deadline = time.monotonic() + timeout
    while True:
        job = (await client.get(location)).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        assert time.monotonic() < deadline
        await asyncio.sleep(0.1)


async def test_atlas_job_is_chunked_by_station_and_merged(client):
    body = atlas_request(stations_per_pass=2, count=8)  # chunk_speeds=20: two stations per chunk
    r = await client.post("/v1/atlases", json=body)
    assert r.status_code == 202, r.text
    assert r.json()["kind"] == "atlas" and r.json()["chunks"]["total"] == 2
    job = await _wait(client, r.headers["location"])
    assert job["state"] == "succeeded", job
    got = (await client.get(f"{r.headers['location']}/result")).json()
    want = json.loads(solve_atlas(AtlasRequest.model_validate(body)).model_dump_json())
    assert [s["lobes"]["boundary"] for s in got["stations"]] == [s["lobes"]["boundary"] for s in want["stations"]]
    assert got["passes"] == want["passes"]
    prov = got["provenance"]  # like every result of the service: how it was made
    assert prov["job_id"] == job["id"] and len(prov["workers"]) == 2 and prov["request_sha256"]
    assert prov["settings"]["max_axial_depth_mm"] == body["max_axial_depth_mm"]
    assert AtlasResult.model_validate(got).provenance.elapsed_s > 0
    chart = await client.get(f"{r.headers['location']}/chart")
    assert chart.status_code == 200 and chart.json()["data"]


async def test_bad_atlas_is_422_naming_the_field_and_nothing_is_queued(client):
    bad = atlas_request()
    bad["toolpath"]["passes"][1]["radial_depth_mm"] = 2.5
    r = await client.post("/v1/atlases", json=bad)
    assert r.status_code == 422
    assert "toolpath.passes[1].radial_depth_mm" in r.text
    bad = atlas_request()
    bad["toolpath"]["passes"] = []
    r = await client.post("/v1/atlases", json=bad)
    assert r.status_code == 422 and "toolpath.passes" in r.text
    assert (await client.get("/v1/jobs")).json()["total"] == 0
