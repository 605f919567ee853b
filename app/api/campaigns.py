"""Campaign uploads (``POST /v1/campaigns``), identification jobs (``POST /v1/identifications``) and
diagnosis jobs (``POST /v1/diagnoses``).

An uploaded zip is checked as a whole by the campaign reader of :mod:`solver.io`; a
campaign with problems is refused with every problem (file, line or JSON path, message) as
problem+json, so nothing is half-imported. An accepted one is stored under
``MILLSTAB_DATA_DIR/campaigns/<id>/`` (written to a temporary folder and renamed into place, so a
reader never sees a partial campaign), owned by the caller's API key. An identification or a
diagnosis job names the campaign's zip by its SHA-256; the zip is kept once in the job store
(content-addressed), so a worker on another machine needs no shared folder.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import uuid
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Depends, Header, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse, Response

from ..jobs import JobService
from .deps import get_owner, get_service, get_settings
from .models import CampaignList, CampaignSummary, DiagnosisRequest, IdentificationRequest, JobStatus
from .problems import ApiProblem, json_body, responses
from .settings import ApiSettings

router = APIRouter()

Owner = Annotated[str, Depends(get_owner)]
Service = Annotated[JobService, Depends(get_service)]
Settings_ = Annotated[ApiSettings, Depends(get_settings)]

ZIP_TYPES = ("application/zip", "application/x-zip-compressed", "application/octet-stream")
_ID_CHARS = frozenset("0123456789abcdef")


class CampaignStore:
    """Campaigns on disk: ``<root>/<id>/campaign.zip`` and ``<root>/<id>/meta.json``.

    Parameters
    ----------
    root : Path
        ``MILLSTAB_DATA_DIR/campaigns``.
    """

    def __init__(self, root: Path):
        self.root = Path(root)

    def _dir(self, campaign_id: str) -> Path | None:
        # ids are uuid hex: anything else never names a folder (no path tricks)
        if len(campaign_id) != 32 or not set(campaign_id) <= _ID_CHARS:
            return None
        return self.root / campaign_id

    def save(self, owner: str, blob: bytes, summary: dict) -> dict:
        """Store a validated campaign atomically; returns its metadata."""
        campaign_id = uuid.uuid4().hex
        meta = {"id": campaign_id, "owner": owner, "created_at": time.time(), "size_bytes": len(blob), **summary}
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{campaign_id}.", dir=self.root))
        try:
            (tmp / "campaign.zip").write_bytes(blob)
            (tmp / "meta.json").write_text(json.dumps(meta), encoding="utf-8")
            for f in tmp.iterdir():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
            os.replace(tmp, self.root / campaign_id)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return meta

    def meta(self, campaign_id: str, owner: str | None = None) -> dict | None:
        d = self._dir(campaign_id)
        if d is None:
            return None
        try:
            meta = json.loads((d / "meta.json").read_text(encoding="utf-8"))
        except (FileNotFoundError, NotADirectoryError):
            return None
        except json.JSONDecodeError:
            from worker.logs import get_logger, log_event

            log_event(get_logger("api"), "campaign.meta_unreadable", 30, exc_info=True, campaign_id=campaign_id)
            return None
        if owner is not None and meta.get("owner") != owner:
            return None
        return meta

    def blob(self, campaign_id: str) -> bytes | None:
        d = self._dir(campaign_id)
        try:
            return None if d is None else (d / "campaign.zip").read_bytes()
        except (FileNotFoundError, NotADirectoryError):
            return None

    def list(self, owner: str) -> list[dict]:
        if not self.root.is_dir():
            return []
        out = []
        for d in self.root.iterdir():
            if d.name.startswith("."):
                continue
            m = self.meta(d.name, owner)
            if m is not None:
                out.append(m)
        return sorted(out, key=lambda m: m["created_at"], reverse=True)

    def delete(self, campaign_id: str) -> None:
        d = self._dir(campaign_id)
        if d is not None:
            shutil.rmtree(d, ignore_errors=True)


def campaign_store(settings: ApiSettings) -> CampaignStore:
    return CampaignStore(settings.data_dir / "campaigns")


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
async def upload_campaign(request: Request, owner: Owner, settings: Settings_):
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype not in ZIP_TYPES:
        raise ApiProblem(415, "Unsupported media type", f"send the campaign zip as the body with Content-Type "
                         f"application/zip (got {ctype or 'none'})", "/problems/unsupported-media-type")
    blob = await request.body()
    meta = await run_in_threadpool(_validate_and_save, settings, owner, blob)
    body = view(meta)
    return JSONResponse(body, status_code=201, headers={"Location": body["links"]["self"]})


def _validate_and_save(settings: ApiSettings, owner: str, blob: bytes) -> dict:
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
    return campaign_store(settings).save(owner, blob, summary_of(data))


@router.get("/v1/campaigns", response_model=CampaignList, tags=["campaigns"],
            summary="The caller's campaigns, newest first", responses=responses(401))
def list_campaigns(owner: Owner, settings: Settings_):
    return {"items": [view(m) for m in campaign_store(settings).list(owner)]}


def _meta_or_404(settings: ApiSettings, campaign_id: str, owner: str) -> dict:
    meta = campaign_store(settings).meta(campaign_id, owner)
    if meta is None:
        raise ApiProblem(404, "Not found", f"no campaign {campaign_id}", "/problems/campaign-not-found")
    return meta


@router.get("/v1/campaigns/{campaign_id}", response_model=CampaignSummary, tags=["campaigns"],
            summary="Summary of a stored campaign: cuts, labels, channels, FRFs",
            responses=responses(401, 404))
def get_campaign(campaign_id: str, owner: Owner, settings: Settings_):
    return view(_meta_or_404(settings, campaign_id, owner))


@router.delete("/v1/campaigns/{campaign_id}", status_code=204, tags=["campaigns"],
               summary="Delete a stored campaign (identification and diagnosis jobs and their results stay)",
               responses={204: {"description": "Deleted"}, **responses(401, 404)})
def delete_campaign(campaign_id: str, owner: Owner, settings: Settings_):
    _meta_or_404(settings, campaign_id, owner)
    campaign_store(settings).delete(campaign_id)
    return Response(status_code=204)


@router.post("/v1/identifications", status_code=202, dependencies=[Depends(json_body)], response_model=JobStatus, tags=["jobs"],
             summary="Submit an identification job on a stored campaign (millstab.identification/1 result)",
             responses={**responses(400, 401, 404, 413, 415, 422)})
def submit_identification(body: IdentificationRequest, owner: Owner, service: Service, settings: Settings_,
                          idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200)] = None):
    return _submit_on_campaign(service, settings, owner, "identify", body.campaign_id, idempotency_key)


@router.post("/v1/diagnoses", status_code=202, dependencies=[Depends(json_body)], response_model=JobStatus, tags=["jobs"],
             summary="Submit a diagnosis job on a stored campaign (millstab.diagnosis/1 result)",
             responses={**responses(400, 401, 404, 413, 415, 422)})
def submit_diagnosis(body: DiagnosisRequest, owner: Owner, service: Service, settings: Settings_,
                     idempotency_key: Annotated[str | None, Header(alias="Idempotency-Key", max_length=200)] = None):
    return _submit_on_campaign(service, settings, owner, "diagnose", body.campaign_id, idempotency_key)


def _submit_on_campaign(service: JobService, settings: ApiSettings, owner: str, kind: str, campaign_id: str,
                        idempotency_key: str | None):
    """Submit a ``kind`` job whose one unit carries the stored campaign's zip; the job's request
    (what idempotency compares) is the campaign id alone."""
    from .routes import submit_response

    _meta_or_404(settings, campaign_id, owner)
    blob = campaign_store(settings).blob(campaign_id)
    if blob is None:
        raise ApiProblem(404, "Not found", f"no campaign {campaign_id}", "/problems/campaign-not-found")
    request = {"campaign_id": campaign_id}
    # the zip is kept once in the job store, under its SHA-256; the job names it
    payload = {"campaign_id": campaign_id, "campaign_sha256": service.store.put_blob(blob)}
    return submit_response(service, owner, kind, request, idempotency_key, payloads=[payload])


def load_campaign(settings: ApiSettings, campaign_id: str):
    """The stored campaign ``campaign_id`` as loaded data (for the identification charts)."""
    from solver.io import read_campaign

    blob = campaign_store(settings).blob(campaign_id)
    return None if blob is None else read_campaign(blob)
