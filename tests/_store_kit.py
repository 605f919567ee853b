"""The job-store fixture of the store tests: every test runs against both stores, SQLite (the
embedded mode) and Redis (the distributed mode) on the real server of the ``redis_url`` fixture."""

from __future__ import annotations

import uuid

import pytest

from worker.redis_store import RedisStore
from worker.store import Store

LEASE_S = 0.6  # short, so that expiry is tested in well under a second of waiting


@pytest.fixture(params=["sqlite", "redis"])
def store(request, tmp_path):
    if request.param == "sqlite":
        s = Store(tmp_path / "jobs.sqlite3", lease_s=LEASE_S)
    else:
        url = request.getfixturevalue("redis_url")
        # a prefix of its own: tests share the server but never see each other's keys
        s = RedisStore(url, lease_s=LEASE_S, prefix=f"test:{uuid.uuid4().hex}:")
    yield s
    s.close()
