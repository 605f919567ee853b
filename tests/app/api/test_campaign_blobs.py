"""A campaign is kept once in the job store, content-addressed: identification and diagnosis jobs
name its SHA-256 instead of carrying the zip."""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import httpx
import pytest

from app.api import create_app
from app.api.settings import ApiSettings

pytestmark = pytest.mark.anyio
SEED = Path(__file__).resolve().parents[2] / "data" / "seed-paper-stability" / "campaign.json"


async def test_jobs_on_a_campaign_name_its_blob_stored_once(tmp_path):
    app = create_app(ApiSettings(data_dir=tmp_path / "data"))  # no workers: the jobs stay queued
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(SEED, "campaign.json")
    blob = buf.getvalue()
    try:
        transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 1))
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            cid = (await c.post("/v1/campaigns", content=blob, headers={"content-type": "application/zip"})).json()["id"]
            for path in ("/v1/identifications", "/v1/identifications", "/v1/diagnoses"):
                assert (await c.post(path, json={"campaign_id": cid})).status_code == 202
        db = app.state.service.store._conn()
        payloads = [json.loads(r[0]) for r in db.execute("SELECT payload FROM units")]
        digest = hashlib.sha256(blob).hexdigest()
        assert payloads == [{"campaign_id": cid, "campaign_sha256": digest}] * 3
        assert db.execute("SELECT COUNT(*) FROM blobs").fetchone()[0] == 1
        assert app.state.service.store.get_blob(digest) == blob
    finally:
        app.state.service.close()
