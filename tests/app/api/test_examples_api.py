"""``GET /v1/examples``: every request of ``app/examples/`` is listed with the kind of job it is,
and is a valid request of that kind (the dashboard submits it to that kind's route)."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from solver import spec
from solver.atlas.spec import AtlasRequest

pytestmark = pytest.mark.anyio

EXAMPLES = Path(__file__).resolve().parents[3] / "app" / "examples"
MODELS = {"lobes": spec.LobeRequest, "simulate": spec.SimulationRequest, "atlas": AtlasRequest}


async def test_every_example_is_listed_as_a_valid_request_of_its_kind(app):
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 50000))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as client:
        listed = (await client.get("/v1/examples")).json()
        assert [e["name"] for e in listed] == sorted(p.stem for p in EXAMPLES.glob("*.json"))
        assert {e["name"]: e["kind"] for e in listed}["atlas_wall"] == "atlas"
        for e in listed:
            r = await client.get(e["url"])
            assert r.status_code == 200, e
            MODELS[e["kind"]].model_validate_json(r.text)
        assert (await client.get("/v1/examples/nothing")).status_code == 404
