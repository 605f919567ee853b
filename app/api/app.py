"""The FastAPI application factory: REST API, problem+json errors, size limit, dashboard."""

from __future__ import annotations

import logging
import threading
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

from worker.execute import problem
from worker.logs import configure_from, get_logger, log_event

from ..jobs import JobService, ServiceUnavailable, TooManyJobs
from ..metrics import Metrics
from . import openapi, problems
from .limits import BodyLimit
from .observe import RequestLog
from .quotas import RateLimit
from .campaigns import import_legacy_campaigns, router as campaign_router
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
    configure_from(settings)
    service = service or JobService(settings)
    import_legacy_campaigns(settings.data_dir / "campaigns", service.store)
    metrics = Metrics(service.store, live_after_s=max(settings.lease_s, 5.0))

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
    app.state.metrics = metrics
    problems.install(app)

    @app.exception_handler(ServiceUnavailable)
    async def _unavailable(request: Request, exc: ServiceUnavailable):
        # the store's or the broker's own error, with its traceback, is the cause of ``exc``
        log_event(get_logger("api"), "request.unavailable", logging.WARNING,
                  exc_info=(type(exc), exc, exc.__traceback__), path=request.url.path)
        return problems.problem_response(
            problem(503, "Service unavailable", f"{exc}; nothing was stored, retry later",
                             "/problems/unavailable", instance=request.url.path),
            {"Retry-After": str(exc.retry_after_s)})

    @app.exception_handler(TooManyJobs)
    async def _too_many(request: Request, exc: TooManyJobs):
        return problems.problem_response(
            problem(429, "Too many jobs", str(exc), "/problems/too-many-jobs", instance=request.url.path,
                    limit="MILLSTAB_MAX_ACTIVE_JOBS_PER_KEY"),
            {"Retry-After": str(exc.retry_after_s)})

    @app.get("/metrics", tags=["health"], summary="Prometheus metrics (text format)",
             responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}}}})
    def get_metrics():
        from prometheus_client import CONTENT_TYPE_LATEST

        return Response(metrics.render(), media_type=CONTENT_TYPE_LATEST)

    openapi.install(app)
    _declare_limit_responses([*router.routes, *campaign_router.routes])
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
    store = settings.resolved_store_url
    app.add_middleware(RateLimit, rate_per_minute=settings.rate_limit_per_minute,
                       redis_url=store if not settings.embedded and store.startswith("redis") else None)
    # outermost: the request id is set before a limit answers, and every answer is logged
    app.add_middleware(RequestLog, metrics=metrics)
    return app


def _declare_limit_responses(routes: list) -> None:
    """Declare in the OpenAPI document the answers that apply to whole groups of routes: 429
    (request rate) on every ``/v1`` route, 429 (active jobs) and 503 (broker or store down) on
    every submit, 410 (expired) on every route of one job."""
    from fastapi.routing import APIRoute

    # the routers' own routes, declared before they are included (an included router's routes
    # need not be listed in app.routes)
    for route in routes:
        if not isinstance(route, APIRoute) or not route.path.startswith("/v1/"):
            continue
        extra = problems.responses(429)
        if "POST" in route.methods and route.path != "/v1/campaigns":
            extra.update(problems.responses(503))
        if route.path.startswith("/v1/jobs/{job_id}"):
            extra.update(problems.responses(410))  # purged at the end of its retention
        for code, spec in extra.items():
            route.responses.setdefault(code, spec)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("millstab")
    except PackageNotFoundError:  # running from a source tree that is not installed
        log_event(get_logger("api"), "version.unknown", 10)
        return "0"
