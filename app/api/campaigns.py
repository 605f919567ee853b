"""Campaign uploads (``POST /v1/campaigns``), identification jobs (``POST /v1/identifications``) and
diagnosis jobs (``POST /v1/diagnoses``).

An uploaded zip is checked as a whole by the campaign reader of :mod:`solver.io`; a
campaign with problems is refused with every problem (file, line or JSON path, message) as
problem+json, so nothing is half-imported. An accepted one is stored in the job store (the
SQLite file of the embedded mode, the Redis of the distributed mode), owned by the caller's API
key: its metadata, and its zip kept once under its SHA-256 (content-addressed), in one
transaction. Every API replica and every worker on the same job store therefore sees it; an
identification or a diagnosis job names the zip by its SHA-256 instead of carrying it.
"""

from __future__ import annotations

import json
import shutil
import time
import uuid
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from ..jobs import JobService, ServiceUnavailable
from .deps import get_owner, get_service, get_settings
from .models import CampaignList, CampaignSummary, DiagnosisRequest, IdentificationRequest, JobStatus
from .problems import ApiProblem, json_body, responses
from .settings import ApiSettings

router = APIRouter()

Owner = Annotated[str, Depends(get_owner)]
Service = Annotated[JobService, Depends(get_service)]
Settings_ = Annotated[ApiSettings, Depends(get_settings)]

ZIP_TYPES = ("application/zip", "application/x-zip-compressed", "application/octet-stream")


def _store_call(fn, *args):
    """A call to the job store's campaigns; an unavailable store is a 503 (nothing is stored)."""
    from worker.store import TRANSIENT_ERRORS

    try:
        return fn(*args)
    except TRANSIENT_ERRORS as exc:
        raise ServiceUnavailable(f"the job store is unavailable: {type(exc).__name__}: {exc}") from exc


def import_legacy_campaigns(folder: Path, store) -> int:
    """Move campaigns that an earlier version kept on disk (``<folder>/<id>/campaign.zip`` and
    ``meta.json``) into the job store; each folder is removed once its campaign is stored.
    Returns how many were moved."""
    from worker.logs import get_logger, log_event

    if not folder.is_dir():
        return 0
    n = 0
    for d in sorted(folder.iterdir()):
        if d.name.startswith(".") or not (d / "meta.json").is_file() or not (d / "campaign.zip").is_file():
            continue
        meta = json.loads((d / "meta.json").read_text(encoding="utf-8"))
        if store.get_campaign(meta["id"]) is None:
            store.put_campaign(meta, (d / "campaign.zip").read_bytes())
        shutil.rmtree(d)
        n += 1
    if n:
        log_event(get_logger("api"), "campaigns.imported", count=n, folder=str(folder))
    return n


def summary_of(data) -> dict:
    """The summary fields of a loaded campaign (``GET /v1/campaigns/{id}``)."""
    from solver.io import summarize

    s = summarize(data)
    c = data.campaign
    model = None if c.model is None else json.loads(c.model.model_dump_json())
    return {
        "title": s.title, "cuts": s.cuts, "cuts_with_signals": s.cuts_with_signals, "labels": s.labels,
        "channels": s.channels, "frfs": s.frfs, "duration_s": list(s.duration_s), "workpieces": s.workpieces,
        "temperatures_degc": s.temperatures_degc, "model": model,
        "spindle_speed_rpm": [min((cut.spindle_speed_rpm for cut in c.cuts), default=None),
                              max((cut.spindle_speed_rpm for cut in c.cuts), default=None)],
    }


def view(meta: dict) -> dict:
    base = f"/v1/campaigns/{meta['id']}"
    from ..jobs import iso

    out = {k: v for k, v in meta.items() if k != "owner"}
    out["created_at"] = iso(meta["created_at"])
    out["links"] = {"self": base, "identify": "/v1/identifications", "diagnose": "/v1/diagnoses"}
    return out


def _problem_of(exc) -> ApiProblem:
    errors = [{"field": f"{p.file}" + (f": {p.where}" if p.where else ""), "file": p.file, "where": p.where,
               "message": p.message, "value": None} for p in exc.problems]
    detail = "; ".join(str(p) for p in exc.problems[:5])
    if len(exc.problems) > 5:
        detail += f"; and {len(exc.problems) - 5} more"
    return ApiProblem(422, "Invalid campaign", f"{len(exc.problems)} problem(s): {detail}", "/problems/invalid-campaign",
                      errors=errors)


_ZIP_BODY = {
    "requestBody": {
        "required": True,
        "description": "A zip of a campaign folder (millstab.campaign/1): campaign.json and the files it names.",
        "content": {t: {"schema": {"type": "string", "format": "binary"}} for t in ZIP_TYPES},
    }
}


@router.post("/v1/campaigns", status_code=201, response_model=CampaignSummary, tags=["campaigns"],
             summary="Upload a campaign zip (millstab.campaign/1); every problem is listed when it is refused",
             openapi_extra=_ZIP_BODY, responses={**responses(401, 413, 415, 422)})
async def upload_campaign(request: Request, owner: Owner, service: Service, settings: Settings_):
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype not in ZIP_TYPES:
        raise ApiProblem(415, "Unsupported media type", f"send the campaign zip as the body with Content-Type "
                         f"application/zip (got {ctype or 'none'})", "/problems/unsupported-media-type")
    blob = await request.body()
    meta = await run_in_threadpool(_validate_and_save, service, settings, owner, blob)
    body = view(meta)
    return JSONResponse(body, status_code=201, headers={"Location": body["links"]["self"]})


def _validate_and_save(service: JobService, settings: ApiSettings, owner: str, blob: bytes) -> dict:
    from solver.io import CampaignError, read_campaign

    if not blob:
        raise ApiProblem(422, "Invalid campaign", "the body is empty: expected a campaign zip", "/problems/invalid-campaign",
                         errors=[{"field": "(zip)", "file": "(zip)", "where": "", "message": "empty body", "value": None}])
    from .quotas import check_campaign_zip

    check_campaign_zip(blob, settings.max_campaign_unpacked_bytes, settings.max_campaign_members)
    try:
        data = read_campaign(blob)
    except CampaignError as exc:
        raise _problem_of(exc) from None
    meta = {"id": uuid.uuid4().hex, "owner": owner, "created_at": time.time(), "size_bytes": len(blob),
            **summary_of(data)}
    return _store_call(service.store.put_campaign, meta, blob)


@router.get("/v1/campaigns", response_model=CampaignList, tags=["campaigns"],
            summary="The caller's campaigns, newest first", responses=responses(401))
def list_campaigns(owner: Owner, service: Service):
    return {"items": [view(m) for m in _store_call(service.store.list_campaigns, owner)]}


def _meta_or_404(service: JobService, campaign_id: str, owner: str) -> dict:
    meta = _store_call(service.store.get_campaign, campaign_id, owner)
    if meta is None:
        raise ApiProblem(404, "Not found", f"no campaign {campaign_id}", "/problems/campaign-not-found")
    return meta


@router.get("/v1/campaigns/{campaign_id}", response_model=CampaignSummary, tags=["campaigns"],
            summary="Summary of a stored campaign: cuts, labels, channels, FRFs",
            responses=responses(401, 404))
def get_campaign(campaign_id: str, owner: Owner, service: Service):
    return view(_meta_or_404(service, campaign_id, owner))


@router.delete("/v1/campaigns/{campaign_id}", status_code=204, tags=["campaigns"],
               summary="Delete a stored campaign (identification and diagnosis jobs and their results stay)",
               responses={204: {"description": "Deleted"}, **responses(401, 404)})
def delete_campaign(campaign_id: str, owner: Owner, service: Service):
    _meta_or_404(service, campaign_id, owner)
    _store_call(service.store.delete_campaign, campaign_id)
    return Response(status_code=204)


@router.post("/v1/identifications", status_code=202, dependencies=[Depends(json_body)], response_model=JobStatus, tags=["jobs"],
             summary="Submit an identification job on a stored campaign (millstab.identification/1 result)",
             responses={**responses(400, 401, 404, 413, 415, 422)})
def submit_identification(body: IdentificationRequest, owner: Owner, service: Service,
                          idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200)] = None):
    return _submit_on_campaign(service, owner, "identify", body.campaign_id, idempotency_key)


@router.post("/v1/diagnoses", status_code=202, dependencies=[Depends(json_body)], response_model=JobStatus, tags=["jobs"],
             summary="Submit a diagnosis job on a stored campaign (millstab.diagnosis/1 result)",
             responses={**responses(400, 401, 404, 413, 415, 422)})
def submit_diagnosis(body: DiagnosisRequest, owner: Owner, service: Service,
                     idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200)] = None):
    return _submit_on_campaign(service, owner, "diagnose", body.campaign_id, idempotency_key)


def _submit_on_campaign(service: JobService, owner: str, kind: str, campaign_id: str, idempotency_key: str | None):
    """Submit a ``kind`` job whose one unit names the stored campaign's zip by its SHA-256; the
    job's request (what idempotency compares) is the campaign id alone."""
    from .routes import submit_response

    meta = _meta_or_404(service, campaign_id, owner)
    request = {"campaign_id": campaign_id}
    payload = {"campaign_id": campaign_id, "campaign_sha256": meta["sha256"]}
    return submit_response(service, owner, kind, request, idempotency_key, payloads=[payload])


def load_campaign(service: JobService, campaign_id: str):
    """The stored campaign ``campaign_id`` as loaded data (for the identification charts); None
    when it was deleted."""
    from solver.io import read_campaign

    meta = service.store.get_campaign(campaign_id)
    blob = None if meta is None else service.store.get_blob(meta["sha256"])
    return None if blob is None else read_campaign(blob)
