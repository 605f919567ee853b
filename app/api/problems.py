"""RFC 9457 problem details: the one shape of every error response."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from worker.execute import problem

from ..validation import field_errors

PROBLEM_JSON = "application/problem+json"


class FieldError(BaseModel):
    field: str = Field(description="Dotted path of the offending field, e.g. system.tool.flutes; for a "
                       "campaign, its file and line or JSON path.")
    message: str
    value: Any = None
    file: str | None = Field(None, description="Campaigns: the file inside the campaign.")
    where: str | None = Field(None, description="Campaigns: line or JSON path in that file ('' for the whole file).")


class Problem(BaseModel):
    """Problem details (RFC 9457)."""

    model_config = ConfigDict(extra="allow")

    type: str = Field("about:blank", description="A URI reference naming the kind of problem.")
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None
    errors: list[FieldError] | None = Field(None, description="One entry per invalid field (422).")


class ApiProblem(Exception):
    """Raised by a route to answer with a problem."""

    def __init__(self, status: int, title: str, detail: str, type_: str = "about:blank",
                 headers: dict[str, str] | None = None, **extra):
        self.body = problem(status, title, detail, type_, **extra)
        self.headers = headers
        super().__init__(detail)


def problem_response(body: dict, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(body, status_code=body["status"], media_type=PROBLEM_JSON, headers=headers)


def responses(*codes: int) -> dict:
    """OpenAPI ``responses`` entries declaring problem bodies for ``codes``."""
    return {c: {"model": Problem, "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
            for c in codes}


_TITLES = {400: "Bad request", 401: "Unauthorized", 403: "Forbidden", 404: "Not found",
           405: "Method not allowed", 406: "Not acceptable", 409: "Conflict", 413: "Request body too large",
           415: "Unsupported media type", 422: "Invalid request", 500: "Internal server error",
           503: "Service unavailable"}


def allowed_methods(request: Request) -> list[str]:
    """Every method the OpenAPI document gives the request's path (Starlette's 405 names only the
    first route's); empty for a path outside the document."""
    import re

    methods: set[str] = set()
    for template, ops in request.app.openapi().get("paths", {}).items():
        pattern = "^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)) + "$"
        if re.match(pattern, request.url.path):
            methods |= {m.upper() for m in ops}
    return sorted(methods)


def json_body(request: Request) -> None:
    """Dependency of the routes that take a JSON body: any other declared media type is refused
    with 415 (a body without a Content-Type is read as JSON)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype and ctype != "application/json" and not (ctype.startswith("application/") and ctype.endswith("+json")):
        raise ApiProblem(415, "Unsupported media type", f"send the request as JSON with Content-Type "
                         f"application/json (got {ctype})", "/problems/unsupported-media-type")


def _json_problem(error: dict, body, path: str) -> dict:
    """422 for a body that is not valid JSON, naming line and column as a JSON parser does."""
    loc = error.get("loc", ())
    pos = loc[1] if len(loc) > 1 and isinstance(loc[1], int) else 0
    text = body.decode("utf-8", "replace") if isinstance(body, bytes) else str(body or "")
    line = text.count("\n", 0, pos) + 1
    column = pos - (text.rfind("\n", 0, pos) + 1) + 1
    reason = (error.get("ctx") or {}).get("error", "JSON decode error")
    where = f"line {line}, column {column}"
    return problem(422, "Invalid request", f"the body is not valid JSON ({where}: {reason})",
                   "/problems/invalid-json", instance=path,
                   errors=[{"field": "(body)", "message": f"{where}: {reason}", "where": where}])


def install(app: FastAPI) -> None:
    """Register the handlers that turn every error into problem+json."""

    @app.exception_handler(ApiProblem)
    async def _api_problem(request: Request, exc: ApiProblem):
        return problem_response({**exc.body, "instance": request.url.path}, exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        raw = exc.errors()
        bad_json = next((e for e in raw if e.get("type") == "json_invalid"), None)
        if bad_json is not None:
            return problem_response(_json_problem(bad_json, exc.body, request.url.path))
        errors = field_errors(raw, skip_prefix=("body",))
        body = problem(422, "Invalid request", "; ".join(f"{x['field']}: {x['message']}" for x in errors),
                       "/problems/invalid-input", errors=errors, instance=request.url.path)
        return problem_response(body)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException):
        title = _TITLES.get(exc.status_code, "Error")
        detail = exc.detail if isinstance(exc.detail, str) else title
        headers = dict(getattr(exc, "headers", None) or {})
        type_ = "about:blank"
        if exc.status_code == 405:
            given = headers.pop("Allow", None) or headers.pop("allow", "")
            allowed = allowed_methods(request) or [m.strip() for m in given.split(",") if m.strip()]
            headers["Allow"] = ", ".join(allowed)
            detail = f"{request.method} is not allowed here; allowed: {', '.join(allowed)}"
        elif exc.status_code == 400 and "parsing the body" in detail:
            # FastAPI's answer to a JSON body that is not UTF-8 text
            detail, type_ = "the body is not UTF-8 text, expected JSON", "/problems/invalid-json"
        return problem_response(problem(exc.status_code, title, detail, type_, instance=request.url.path), headers)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception):
        # never a stack trace on the wire
        return problem_response(problem(500, "Internal server error", f"{type(exc).__name__}",
                                        instance=request.url.path))
