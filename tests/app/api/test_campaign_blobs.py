"""A campaign is kept once in the job store, content-addressed: identification and diagnosis jobs
name its SHA-256 instead of carrying the zip; campaigns an earlier version kept on disk move in."""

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


def test_campaigns_of_an_earlier_version_move_from_the_data_folder_into_the_job_store(tmp_path):
    from app.api.campaigns import import_legacy_campaigns
    from worker.store import Store

    blob = b"PK\x05\x06" + b"\0" * 18  # the bytes are moved as they are
    folder = tmp_path / "campaigns"
    (folder / ("a" * 32)).mkdir(parents=True)
    (folder / ("a" * 32) / "campaign.zip").write_bytes(blob)
    meta = {"id": "a" * 32, "owner": "key:k1", "created_at": 1.0, "size_bytes": len(blob), "title": "old"}
    (folder / ("a" * 32) / "meta.json").write_text(json.dumps(meta))
    (folder / ".tmp-partial").mkdir()  # a write an earlier version left unfinished: not a campaign
    store = Store(tmp_path / "jobs.sqlite3")
    try:
        assert import_legacy_campaigns(folder, store) == 1
        got = store.get_campaign("a" * 32, "key:k1")
        assert got == {**meta, "sha256": hashlib.sha256(blob).hexdigest()} and store.get_blob(got["sha256"]) == blob
        assert not (folder / ("a" * 32)).exists()
        assert import_legacy_campaigns(folder, store) == 0
    finally:
        store.close()


async def test_a_store_unavailable_at_upload_is_503_and_stores_nothing(tmp_path, monkeypatch):
    import sqlite3

    app = create_app(ApiSettings(data_dir=tmp_path / "data"))
    store = app.state.service.store
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.write(SEED, "campaign.json")

    def locked(meta, data):  # what SQLite raises when another writer holds the file past the timeout
        raise sqlite3.OperationalError("database is locked")

    try:
        transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 1))
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            with monkeypatch.context() as m:
                m.setattr(store, "put_campaign", locked)
                r = await c.post("/v1/campaigns", content=buf.getvalue(), headers={"content-type": "application/zip"})
            assert r.status_code == 503 and int(r.headers["retry-after"]) > 0, r.text
            assert r.json()["type"] == "/problems/unavailable" and "nothing was stored" in r.json()["detail"]
            assert (await c.get("/v1/campaigns")).json()["items"] == []
        assert store._conn().execute("SELECT COUNT(*) FROM blobs").fetchone()[0] == 0
    finally:
        app.state.service.close()
