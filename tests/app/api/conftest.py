"""An application on a temporary store, its embedded workers (threads of the test process: same
code path as the worker processes), and ASGI clients."""

from __future__ import annotations

import httpx
import pytest

from app.api import create_app
from app.api.settings import ApiSettings
from worker.embedded import EmbeddedWorkers


@pytest.fixture
def anyio_backend():
    return "asyncio"


@pytest.fixture
def settings(tmp_path):
    # small chunks, so that the chunking path is exercised by modest requests
    return ApiSettings(data_dir=tmp_path / "data", workers=2, chunk_speeds=20, lease_s=3.0, health_timeout_s=5.0)


@pytest.fixture
def app(settings):
    application = create_app(settings)
    yield application
    application.state.service.close()


@pytest.fixture
def workers(settings):
    pool = EmbeddedWorkers(settings, use_threads=True)
    pool.start()
    yield pool
    pool.stop()


@pytest.fixture
async def client(app, workers):
    transport = httpx.ASGITransport(app=app, client=("127.0.0.1", 50000))
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as c:
        yield c


@pytest.fixture
def remote_client(app, workers):
    """Clients that are not on localhost (they need an API key)."""
    clients = []

    def make(headers: dict | None = None) -> httpx.AsyncClient:
        transport = httpx.ASGITransport(app=app, client=("192.0.2.10", 40000))
        c = httpx.AsyncClient(transport=transport, base_url="http://testserver", headers=headers or {})
        clients.append(c)
        return c

    yield make
