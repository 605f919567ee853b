"""The REST routes (``/v1``) and the health check."""

from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, StreamingResponse

from solver import spec
from solver.atlas.spec import AtlasRequest
from worker.logs import get_logger, log_event
from worker.store import IdempotencyConflict
from ..jobs import JobService, job_view
from .charts import figure_data, figures
from .deps import get_owner, get_service, get_settings
from .models import ExampleInfo, Health, JobList, JobStatus
from .problems import ApiProblem, json_body, responses
from .settings import ApiSettings

EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"

router = APIRouter()
log = get_logger("api")

Owner = Annotated[str, Depends(get_owner)]
Service = Annotated[JobService, Depends(get_service)]
IdemKey = Annotated[
    str | None,
    Header(alias="Idempotency-Key", max_length=200,
           description="Makes a retried submit return the same job; reusing it with another body is refused (422)."),
]

_AUTH = responses(401)
#: one server-sent event of /v1/jobs/{job_id}/events: `data` is the job's status (JSON), or null
#: when the job was deleted meanwhile
SSE_EVENT = {
    "type": "object",
    "properties": {
        "event": {"type": "string", "enum": ["progress", "end"]},
        "data": {"type": "string", "contentMediaType": "application/json",
                 "description": "The job's status (as GET /v1/jobs/{job_id}), or null"},
        "id": {"type": "string"},
    },
    "required": ["event", "data"],
}


def submit_response(service: JobService, owner: str, kind: str, body, key: str | None,
                    payloads: list | None = None) -> JSONResponse:
    """Submit a job and answer 202 with its status and Location (the same job again for a
    replayed Idempotency-Key)."""
    try:
        sub = service.submit(owner, kind, body, key, payloads=payloads)
    except IdempotencyConflict as exc:
        raise ApiProblem(422, "Idempotency key reused", f"this Idempotency-Key was used for job {exc.job_id} "
                         "with a different request body", "/problems/idempotency-key-reused")
    view = job_view(sub.job)
    headers = {"Location": view["links"]["self"]}
    if not sub.created:
        headers["Idempotent-Replayed"] = "true"
    return JSONResponse(view, status_code=202, headers=headers)


@router.post("/v1/lobes", status_code=202, dependencies=[Depends(json_body)],
             response_model=JobStatus, tags=["jobs"],
             summary="Submit a stability lobe job (millstab.lobes/1)",
             responses={**_AUTH, **responses(413, 415, 422)})
def submit_lobes(body: spec.LobeRequest, owner: Owner, service: Service, idempotency_key: IdemKey = None):
    return submit_response(service, owner, "lobes", body, idempotency_key)


@router.post("/v1/simulations", status_code=202,
             dependencies=[Depends(json_body)],
             response_model=JobStatus, tags=["jobs"],
             summary="Submit a time-domain simulation job (millstab.simulate/1)",
             responses={**_AUTH, **responses(413, 415, 422)})
def submit_simulation(body: spec.SimulationRequest, owner: Owner, service: Service,
                      idempotency_key: IdemKey = None):
    return submit_response(service, owner, "simulate", body, idempotency_key)


@router.post("/v1/atlases", status_code=202, dependencies=[Depends(json_body)], response_model=JobStatus,
             tags=["jobs"], summary="Submit a stability atlas job along a tool path (millstab.atlas/1)",
             responses={**_AUTH, **responses(413, 415, 422)})
def submit_atlas(body: AtlasRequest, owner: Owner, service: Service, idempotency_key: IdemKey = None):
    return submit_response(service, owner, "atlas", body, idempotency_key)


def _job_or_404(service: JobService, job_id: str, owner: str):
    job = service.store.get_job(job_id, owner)
    if job is None:
        if service.store.expired(job_id, owner):
            raise ApiProblem(410, "Gone", f"job {job_id} and its result were deleted at the end of their "
                             "retention (MILLSTAB_RESULT_TTL_DAYS)", "/problems/job-expired")
        raise ApiProblem(404, "Not found", f"no job {job_id}", "/problems/job-not-found")
    return job


@router.get("/v1/jobs", response_model=JobList, tags=["jobs"], summary="The caller's jobs, newest first",
            responses={**_AUTH, **responses(422)})
def list_jobs(request: Request, owner: Owner, service: Service,
              settings: Annotated[ApiSettings, Depends(get_settings)],
              limit: Annotated[int, Query(ge=1, le=100)] = 20,
              offset: Annotated[int, Query(ge=0, le=10**9)] = 0):
    limit = min(limit, settings.page_size_max)
    jobs, total = service.store.list_jobs(owner, limit, offset)
    nxt = None
    if offset + len(jobs) < total:
        nxt = f"/v1/jobs?limit={limit}&offset={offset + limit}"
    return {"items": [job_view(j) for j in jobs], "total": total, "limit": limit, "offset": offset, "next": nxt}


@router.get("/v1/jobs/{job_id}", response_model=JobStatus, tags=["jobs"], summary="Status of a job",
            responses={**_AUTH, **responses(404)})
def get_job(job_id: str, owner: Owner, service: Service):
    return job_view(_job_or_404(service, job_id, owner))


def _finished(service: JobService, job_id: str, owner: str):
    job = _job_or_404(service, job_id, owner)
    if job.state != "succeeded":
        extra = {"state": job.state}
        if job.error:
            extra["job_error"] = json.loads(job.error)
        raise ApiProblem(409, "No result", f"job {job_id} is {job.state}", "/problems/job-not-succeeded", **extra)
    return job


@router.get("/v1/jobs/{job_id}/result", tags=["jobs"], summary="The result JSON of a succeeded job",
            responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       **_AUTH, **responses(404, 409)})
def get_result(job_id: str, owner: Owner, service: Service):
    job = _finished(service, job_id, owner)
    return Response(job.result, media_type="application/json")


@router.get("/v1/jobs/{job_id}/chart", tags=["jobs"],
            summary="A Plotly figure of the result (JSON, plain lists)",
            responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       **_AUTH, **responses(404, 409, 500)})
def get_chart(job_id: str, owner: Owner, service: Service,
              figure: Annotated[str | None, Query(max_length=64, description="Which figure (simulations: "
                                                   "force, spectrum, chip_thickness, surface; identifications: "
                                                   "stability, frf, coefficients; diagnoses: stability, hypotheses); "
                                                   "default the first. "
                                                   "The X-Chart-Figures header lists them.")] = None):
    job = _finished(service, job_id, owner)
    context = None
    if job.kind == "identify":
        from .campaigns import load_campaign

        context = load_campaign(service, json.loads(job.request)["campaign_id"])
        if context is None:
            raise ApiProblem(404, "No chart", "the campaign of this identification was deleted", "/problems/no-chart")
    try:
        figs = figures(job.kind, job.result, context)
    except Exception as exc:  # noqa: BLE001 - a chart builder's failure is a problem, not a dropped connection
        log_event(log, "chart.failed", logging.ERROR, exc_info=True, job_id=job_id, kind=job.kind, figure=figure)
        raise ApiProblem(500, "Chart failed", f"the {job.kind} chart could not be drawn: {type(exc).__name__}: {exc}",
                         "/problems/chart-failed") from None
    if not figs:
        raise ApiProblem(404, "No chart", f"no chart is available for {job.kind} jobs", "/problems/no-chart")
    name = figure or next(iter(figs))
    if name not in figs:
        raise ApiProblem(404, "No chart", f"no figure {name!r}; available: {', '.join(figs)}", "/problems/no-chart")
    return JSONResponse(figure_data(figs[name]), headers={"X-Chart-Figures": ",".join(figs)})


@router.get("/v1/jobs/{job_id}/events", tags=["jobs"],
            summary="Server-sent events: a `progress` event on each change, `end` when the job is finished",
            responses={200: {"content": {"text/event-stream": {"schema": SSE_EVENT}}},
                       **_AUTH, **responses(404)})
async def job_events(job_id: str, request: Request, owner: Owner, service: Service,
                     last_event_id: Annotated[str | None, Header(
                         alias="Last-Event-ID", max_length=64,
                         description="Sent by a reconnecting client: the state it has seen is not sent again.")] = None):
    job = await run_in_threadpool(_job_or_404, service, job_id, owner)
    try:
        seen = float(last_event_id) if last_event_id else None
    except ValueError:
        seen = None  # not an id of ours: start afresh

    async def stream():
        last = None
        current = job
        beat = time.monotonic()
        while True:
            view = job_view(current)
            key = (view["state"], view["progress"], view["chunks"]["done"])
            if key != last:
                last = key
                if seen is None or current.updated_at > seen:
                    yield f"event: progress\nid: {current.updated_at!r}\ndata: {json.dumps(view)}\n\n"
            elif time.monotonic() - beat > 15:
                yield ": keep-alive\n\n"  # proxies close silent connections
                beat = time.monotonic()
            if current.terminal:
                yield f"event: end\ndata: {json.dumps(view)}\n\n"
                return
            if await request.is_disconnected() or request.app.state.stopping.is_set():
                return  # the client left, or the server is shutting down (clients reconnect)
            await asyncio.sleep(0.2)
            nxt = await run_in_threadpool(service.store.get_job, job_id, owner)
            if nxt is None:  # deleted meanwhile
                yield "event: end\ndata: null\n\n"
                return
            current = nxt

    return StreamingResponse(stream(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})


@router.delete("/v1/jobs/{job_id}", tags=["jobs"],
               summary="Cancel a queued or running job (202); delete a finished job and its result (204)",
               responses={202: {"model": JobStatus}, 204: {"description": "Deleted"}, **_AUTH, **responses(404)},
               status_code=202)
def delete_job(job_id: str, owner: Owner, service: Service):
    job = _job_or_404(service, job_id, owner)
    if job.terminal:
        service.store.delete_job(job_id)
        log_event(log, "job.deleted", job_id=job_id, kind=job.kind, state=job.state)
        return Response(status_code=204)
    was = job.state
    job = service.store.cancel_job(job_id)
    log_event(log, "job.cancelled", job_id=job_id, kind=job.kind, previous_state=was, state=job.state)
    return JSONResponse(job_view(job), status_code=202)


# ----------------------------------------------------------------------------- schemas, examples
@router.get("/v1/schemas", tags=["schemas"], summary="Names of the published JSON Schemas",
            response_model=list[str])
def list_schemas():
    return sorted(spec.schemas())


@router.get("/v1/schemas/{name}", tags=["schemas"], summary="JSON Schema of a spec document",
            responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       **responses(404)})
def get_schema(name: str):
    models = spec.schemas()
    if name not in models:
        raise ApiProblem(404, "Not found", f"no schema {name!r}; known: {', '.join(sorted(models))}",
                         "/problems/schema-not-found")
    return JSONResponse(models[name].model_json_schema())


#: an example's name prefix -> the kind of job it is a request of
EXAMPLE_KINDS = {"lobes_": "lobes", "simulate_": "simulate", "atlas_": "atlas"}


def _examples() -> dict[str, tuple[Path, str]]:
    out = {}
    for p in sorted(EXAMPLES_DIR.glob("*.json")):
        kind = next((k for prefix, k in EXAMPLE_KINDS.items() if p.stem.startswith(prefix)), None)
        if kind is not None:
            out[p.stem] = (p, kind)
    return out


@router.get("/v1/examples", tags=["examples"], summary="Example requests shipped with millstab",
            response_model=list[ExampleInfo])
def list_examples():
    return [{"name": n, "kind": kind, "url": f"/v1/examples/{n}"} for n, (_, kind) in _examples().items()]


@router.get("/v1/examples/{name}", tags=["examples"], summary="One example request",
            responses={200: {"content": {"application/json": {"schema": {"type": "object"}}}},
                       **responses(404)})
def get_example(name: str):
    found = _examples().get(name)
    if found is None:
        raise ApiProblem(404, "Not found", f"no example {name!r}", "/problems/example-not-found")
    return Response(found[0].read_text(encoding="utf-8"), media_type="application/json")


# -------------------------------------------------------------------------------------- health
@router.get("/healthz", tags=["health"], response_model=Health,
            summary="Queues a probe job and waits until a worker has run it",
            responses=responses(503))
async def healthz(service: Service, settings: Annotated[ApiSettings, Depends(get_settings)]):
    t0 = time.monotonic()
    try:
        sub = await run_in_threadpool(service.submit, "_health", "ping", {})
    except Exception as exc:  # noqa: BLE001 - the broker or the store is down: that is the answer
        log_event(log, "health.unavailable", logging.WARNING, exc_info=True)
        raise ApiProblem(503, "Service unavailable", f"cannot queue a job: {type(exc).__name__}: {exc}",
                         "/problems/unhealthy")
    job_id = sub.job.id
    try:
        while time.monotonic() - t0 < settings.health_timeout_s:
            job = await run_in_threadpool(service.store.get_job, job_id)
            if job is not None and job.state == "succeeded":
                return {"status": "ok", "mode": service.mode, "pickup_s": round(time.monotonic() - t0, 4)}
            if job is None or job.terminal:
                break
            await asyncio.sleep(0.05)
    finally:
        await run_in_threadpool(_drop_probe, service, job_id)
    raise ApiProblem(503, "Service unavailable",
                     f"no worker ran the probe job within {settings.health_timeout_s} s", "/problems/unhealthy")


def _drop_probe(service: JobService, job_id: str) -> None:
    service.store.cancel_job(job_id)
    service.store.delete_job(job_id)
