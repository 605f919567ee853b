"""The FastAPI application factory: REST API, problem+json errors, size limit, dashboard."""

from __future__ import annotations

import threading
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from ..jobs import JobService
from . import openapi, problems
from .limits import BodyLimit
from .campaigns import router as campaign_router
from .routes import router
from .settings import ApiSettings

DASHBOARD = Path(__file__).resolve().parents[1] / "dashboard" / "static"


def plotly_js() -> Path:
    """plotly.min.js as shipped inside the installed plotly package (the dashboard works offline)."""
    import importlib.util

    origin = importlib.util.find_spec("plotly").origin
    return Path(origin).parent / "package_data" / "plotly.min.js"


def create_app(settings: ApiSettings | None = None, service: JobService | None = None,
               embedded_workers: str | None = None) -> FastAPI:
    """The millstab web application.

    Parameters
    ----------
    settings : ApiSettings, optional
        Default: read from the ``MILLSTAB_*`` environment.
    service : JobService, optional
        Default: a service on ``settings`` (embedded or Celery dispatch by ``MILLSTAB_BROKER_URL``).
    embedded_workers : {"processes", "threads"}, optional
        Embedded mode: start local workers with the application (``millstab serve`` uses
        processes). None: workers are started elsewhere.
    """
    settings = settings or ApiSettings()
    service = service or JobService(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        workers = None
        if embedded_workers and settings.embedded:
            from worker.embedded import EmbeddedWorkers

            workers = EmbeddedWorkers(settings, use_threads=embedded_workers == "threads")
            workers.start()
        app.state.workers = workers
        service.start_maintenance()
        try:
            yield
        finally:
            app.state.stopping.set()
            if workers is not None:
                workers.stop()
            service.close()

    app = FastAPI(
        title="millstab",
        version=_version(),
        summary="Milling stability: lobe diagrams and time-domain simulation as jobs.",
        description="Submit a job, follow it (`/v1/jobs/{id}`, server-sent `/events`), read its result "
        "and chart. Errors are RFC 9457 problem details. An `X-API-Key` header is needed except for calls "
        "from localhost to a service in the embedded mode. See docs/service.md.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.service = service
    # set at shutdown: open event streams end, so that the server does not wait for them
    app.state.stopping = threading.Event()
    app.state.workers = None
    problems.install(app)
    openapi.install(app)
    app.include_router(router)
    app.include_router(campaign_router)

    @app.get("/", include_in_schema=False)
    def dashboard():
        return HTMLResponse((DASHBOARD / "index.html").read_text(encoding="utf-8"))

    @app.get("/static/plotly.min.js", include_in_schema=False)
    def plotly():
        return FileResponse(plotly_js(), media_type="text/javascript")

    if DASHBOARD.is_dir():
        app.mount("/static", StaticFiles(directory=DASHBOARD), name="static")
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes,
                       path_limits={"/v1/campaigns": settings.max_campaign_bytes})
    return app


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("millstab")
    except Exception:  # noqa: BLE001 - running from a source tree
        return "0"
