"""Limits as settings: request rate and active jobs per key (429 + Retry-After), campaign
unpacked size and member count (413), trusted proxies and keyless localhost, key ids. Each
refusal is problem+json naming its setting and stores nothing."""

from __future__ import annotations

import io
import zipfile

import httpx
import pytest

from app.api import create_app
from app.api.settings import ApiSettings

pytestmark = pytest.mark.anyio


def _client(app, host="127.0.0.1", headers=None) -> httpx.AsyncClient:
    transport = httpx.ASGITransport(app=app, client=(host, 4000))
    return httpx.AsyncClient(transport=transport, base_url="http://t", headers=headers or {})


@pytest.fixture
def make_app(tmp_path):
    made = []

    def make(**kw):
        app = create_app(ApiSettings(data_dir=tmp_path / "data", **kw))
        made.append(app)
        return app

    yield make
    for app in made:
        app.state.service.close()


async def test_request_rate_per_key_is_429_with_retry_after(make_app):
    app = make_app(rate_limit_per_minute=3)
    _, a = app.state.service.store.create_key("a")
    _, b = app.state.service.store.create_key("b")
    async with _client(app, "192.0.2.1", {"X-API-Key": a}) as ca, _client(app, "192.0.2.1", {"X-API-Key": b}) as cb:
        codes = [(await ca.get("/v1/jobs")).status_code for _ in range(3)]
        r = await ca.get("/v1/jobs")
        other = await cb.get("/v1/jobs")
    assert codes == [200, 200, 200]
    assert r.status_code == 429 and r.headers["content-type"] == "application/problem+json"
    assert 1 <= int(r.headers["retry-after"]) <= 20  # one token per 20 s
    assert r.json()["limit"] == "MILLSTAB_RATE_LIMIT_PER_MINUTE" and "MILLSTAB_RATE_LIMIT_PER_MINUTE" in r.json()["detail"]
    assert other.status_code == 200  # another key has its own budget


async def test_active_jobs_per_key_is_429_and_stores_nothing(make_app, lobe_request):
    app = make_app(max_active_jobs_per_key=2)  # no workers: the jobs stay queued
    async with _client(app) as c:
        first = [await c.post("/v1/lobes", json=lobe_request(count=30 + i)) for i in range(2)]
        r = await c.post("/v1/lobes", json=lobe_request(count=40))
        assert [x.status_code for x in first] == [202, 202]
        assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
        assert r.json()["limit"] == "MILLSTAB_MAX_ACTIVE_JOBS_PER_KEY"
        assert (await c.get("/v1/jobs")).json()["total"] == 2
        await c.delete(first[0].headers["location"])  # cancelled: no longer active
        assert (await c.post("/v1/lobes", json=lobe_request(count=40))).status_code == 202


async def test_a_replayed_submit_at_the_active_jobs_limit_returns_its_job(make_app, lobe_request):
    app = make_app(max_active_jobs_per_key=1)  # no workers: the job stays queued
    async with _client(app) as c:
        body = lobe_request(count=30)
        first = await c.post("/v1/lobes", json=body, headers={"Idempotency-Key": "k1"})
        again = await c.post("/v1/lobes", json=body, headers={"Idempotency-Key": "k1"})
        assert first.status_code == 202 and again.status_code == 202, again.text
        assert again.headers["idempotent-replayed"] == "true"
        assert again.json()["id"] == first.json()["id"]
        # the same key with another body is still refused as such; a new key is over the limit
        other = await c.post("/v1/lobes", json=lobe_request(count=31), headers={"Idempotency-Key": "k1"})
        assert other.status_code == 422 and other.json()["type"] == "/problems/idempotency-key-reused"
        fresh = await c.post("/v1/lobes", json=body, headers={"Idempotency-Key": "k2"})
        assert fresh.status_code == 429
        assert (await c.get("/v1/jobs")).json()["total"] == 1


def _zip(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


@pytest.mark.parametrize("setting, value, files", [
    ("max_campaign_members", 2, {"campaign.json": b"{}", "a.csv": b"1", "b.csv": b"2"}),
    ("max_campaign_unpacked_bytes", 4096, {"campaign.json": b"{}", "big.csv": b"0" * 100_000}),
])
async def test_campaign_zip_limits_are_413_naming_the_setting(make_app, setting, value, files):
    app = make_app(**{setting: value})
    blob = _zip(files)
    assert len(blob) < 4096  # small on the wire: the unpacked size is what is refused
    async with _client(app) as c:
        r = await c.post("/v1/campaigns", content=blob, headers={"content-type": "application/zip"})
        listed = (await c.get("/v1/campaigns")).json()["items"]
    assert r.status_code == 413 and r.json()["limit"] == f"MILLSTAB_{setting.upper()}"
    assert listed == []


async def test_keyless_localhost_never_trusts_a_proxy(make_app):
    plain = make_app()
    async with _client(plain) as c:
        assert (await c.get("/v1/jobs")).status_code == 200
        # a proxy on this host relays someone else: it says so in X-Forwarded-For
        r = await c.get("/v1/jobs", headers={"X-Forwarded-For": "203.0.113.9"})
        assert r.status_code == 401
    # a trusted proxy on this host may hide the client altogether: no keyless calls at all
    proxied = make_app(trusted_proxies="127.0.0.1")
    async with _client(proxied) as c:
        assert (await c.get("/v1/jobs")).status_code == 401
        _, key = proxied.state.service.store.create_key("k")
        assert (await c.get("/v1/jobs", headers={"X-API-Key": key})).status_code == 200


def test_key_ids_are_128_bit_and_distinct(tmp_path):
    from worker.store import Store

    store = Store(tmp_path / "s.sqlite3")
    ids = {store.create_key(f"k{i}")[0].id for i in range(200)}
    assert len(ids) == 200 and all(len(i) == 32 and int(i, 16) >= 0 for i in ids)
    store.close()


async def test_an_expired_job_answers_410_and_an_unknown_one_404(make_app, lobe_request):
    import time

    app = make_app()
    store = app.state.service.store
    async with _client(app) as c:
        loc = (await c.post("/v1/lobes", json=lobe_request(count=30))).headers["location"]
        job_id = loc.rsplit("/", 1)[1]
        unit = store.claim("w")
        store.finish_unit(unit, "{}")
        store.complete_job(job_id, "{}")
        assert (await c.get(loc + "/result")).status_code == 200
        time.sleep(0.02)
        assert store.purge(0.01) == 1  # the retention is over
        for path in (loc, loc + "/result", loc + "/chart"):
            r = await c.get(path)
            assert r.status_code == 410 and r.json()["type"] == "/problems/job-expired", path
            assert "MILLSTAB_RESULT_TTL_DAYS" in r.json()["detail"]
        assert (await c.get("/v1/jobs/" + "0" * 32)).status_code == 404
