"""The OpenAPI document as the service behaves: optional API key, problem+json errors, the rules
JSON Schema cannot state, and links from each submit to the job it creates.

FastAPI's generated document is completed here once, on first request of ``/openapi.json``:

- ``X-API-Key`` is a security scheme that may be left out (``security: [{APIKeyHeader: []}, {}]``):
  an embedded-mode service answers keyless calls from localhost; elsewhere a call without a key
  gets 401, documented on every guarded operation;
- every 422 is ``application/problem+json`` (FastAPI documents its own validation shape);
- routes taking a JSON body document 400 (a body that is not UTF-8) and 415 (another media type);
- the lobe and simulation submits carry a small example body that runs;
- the 422 of a submit names the cross-field rules that a schema-valid body may still break;
- the 202 of a submit links to the job's status, result, chart, events and cancel, and the 201 of
  a campaign upload to the campaign and to the jobs that run on it (``$response.body#/id``).
"""

from __future__ import annotations

import json
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from .problems import PROBLEM_JSON

_PROBLEM_CONTENT = {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}

#: what a schema-valid body may still break (checked by the spec models), by submit route
CROSS_FIELD_RULES = {
    "/v1/lobes": ["operation.radial_depth_mm at most system.tool.diameter_mm",
                  "system.tool.pitch_angles_deg: one angle per flute, summing to 360",
                  "system.machine: at least one mode or a measured frf",
                  "spindle_speed_rpm.stop > start when count > 1",
                  "a positive c*T with a temperature_law",
                  "solver limits (e.g. multifrequency harmonics at low speeds) answer when the job runs"],
    "/v1/simulations": ["operation.radial_depth_mm at most system.tool.diameter_mm",
                        "system.tool.pitch_angles_deg: one angle per flute, summing to 360",
                        "system.machine: at least one mode or a measured frf",
                        "ramp_revolutions less than revolutions",
                        "thermal.heat_capacity_j_per_k unless the workpiece has a finite-element geometry"],
    "/v1/campaigns": ["the body is a zip holding a valid campaign.json and the files it names"],
    "/v1/identifications": ["campaign_id names a stored campaign of the caller (404 otherwise)"],
    "/v1/diagnoses": ["campaign_id names a stored campaign of the caller (404 otherwise)"],
}

JOB_LINKS = {
    "GetJob": ("get_job", "Status of the job"),
    "GetJobResult": ("get_result", "Its result, once succeeded"),
    "GetJobChart": ("get_chart", "Its chart, once succeeded"),
    "GetJobEvents": ("job_events", "Its server-sent events"),
    "CancelJob": ("delete_job", "Cancel it (or delete it when finished)"),
}


EXAMPLES_DIR = Path(__file__).resolve().parents[1] / "examples"


def request_examples() -> dict[str, dict]:
    """A small valid body per submit route, from the shipped examples (a few speeds, a short cut),
    so that a client, or a contract test, can start from one that runs."""
    lobes = json.loads((EXAMPLES_DIR / "lobes_benchmark.json").read_text(encoding="utf-8"))
    lobes |= {"spindle_speed_rpm": {"start": 8000.0, "stop": 12000.0, "count": 5}, "method": "zoa"}
    sim = json.loads((EXAMPLES_DIR / "simulate_seed_stable_16400rpm.json").read_text(encoding="utf-8"))
    sim |= {"revolutions": 10, "record": ["Fx_N", "Fy_N"]}
    return {"/v1/lobes": lobes, "/v1/simulations": sim}


def _operation_ids(doc: dict) -> dict[str, str]:
    """Route function name -> operationId (FastAPI's ids start with the function's name)."""
    out = {}
    for ops in doc["paths"].values():
        for op in ops.values():
            oid = op.get("operationId", "")
            for name in ("get_job", "get_result", "get_chart", "job_events", "delete_job", "get_campaign",
                         "delete_campaign", "submit_identification", "submit_diagnosis"):
                if oid.startswith(name + "_v1_"):
                    out[name] = oid
    return out


def complete(doc: dict) -> dict:
    """Complete FastAPI's document in place (see the module docstring); returns it."""
    ids = _operation_ids(doc)
    examples = request_examples()
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            if op.get("security"):
                op["security"] = [*op["security"], {}]
            responses = op.setdefault("responses", {})
            if "422" in responses:
                responses["422"]["content"] = _PROBLEM_CONTENT
                rules = CROSS_FIELD_RULES.get(path)
                if rules and method == "post":
                    responses["422"]["description"] = (
                        "Invalid request (problem details, one entry per field). Besides the schema, the "
                        "body must satisfy: " + "; ".join(rules) + ".")
            body = op.get("requestBody", {}).get("content", {})
            if path in examples and "application/json" in body:
                body["application/json"]["example"] = examples[path]
            if "application/json" in body:
                responses.setdefault("400", {"description": "The body is not UTF-8 text",
                                             "content": _PROBLEM_CONTENT})
                responses.setdefault("415", {"description": "The body is not JSON (Content-Type)",
                                             "content": _PROBLEM_CONTENT})
            if method == "post" and "202" in responses:
                responses["202"]["links"] = {
                    name: {"operationId": ids[fn], "parameters": {"job_id": "$response.body#/id"},
                           "description": text}
                    for name, (fn, text) in JOB_LINKS.items() if fn in ids
                }
            if path == "/v1/campaigns" and method == "post" and "201" in responses:
                links = {
                    "GetCampaign": {"operationId": ids.get("get_campaign"),
                                    "parameters": {"campaign_id": "$response.body#/id"}},
                    "DeleteCampaign": {"operationId": ids.get("delete_campaign"),
                                       "parameters": {"campaign_id": "$response.body#/id"}},
                    "Identify": {"operationId": ids.get("submit_identification"),
                                 "requestBody": {"campaign_id": "$response.body#/id"}},
                    "Diagnose": {"operationId": ids.get("submit_diagnosis"),
                                 "requestBody": {"campaign_id": "$response.body#/id"}},
                }
                responses["201"]["links"] = {k: v for k, v in links.items() if v["operationId"]}
    return doc


def install(app: FastAPI) -> None:
    """Serve the completed document at ``/openapi.json``."""

    def openapi() -> dict:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version, summary=app.summary,
                              description=app.description, routes=app.routes)
            app.openapi_schema = complete(doc)
        return app.openapi_schema

    app.openapi = openapi
