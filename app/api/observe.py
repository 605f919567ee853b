"""Request logging, request ids and request latency metrics (ASGI middleware).

Every HTTP request gets an id: the client's ``X-Request-ID`` when it is a short token
(letters, digits, ``-_.:``, at most 128), else a new one. It is returned as ``X-Request-ID``,
set as :data:`worker.logs.request_id_var` while the request is served (so every log line and
every job it submits carries it), and logged in one ``request`` line with method, route
template, status, duration and the caller's key id (never the secret). An exception that
escapes a route is logged with its traceback and answered with the 500 problem.
"""

from __future__ import annotations

import json
import logging
import re
import time
import uuid

from worker.execute import problem
from worker.logs import get_logger, log_event, request_id_var

log = get_logger("api")
_REQUEST_ID = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")


def route_of(scope) -> str:
    """The route template that served ``scope`` (``/v1/jobs/{job_id}``), or ``unmatched``."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    if path:
        return path
    return "unmatched"


class RequestLog:
    """ASGI middleware: request id, one log line and one latency sample per HTTP request."""

    def __init__(self, app, metrics=None):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        given = next((v.decode("latin-1") for k, v in scope.get("headers", ()) if k == b"x-request-id"), None)
        rid = given if given and _REQUEST_ID.match(given) else uuid.uuid4().hex
        token = request_id_var.set(rid)
        t0 = time.perf_counter()
        status = 500
        started = False

        async def send_with_id(message):
            nonlocal status, started
            if message["type"] == "http.response.start":
                status, started = message["status"], True
                message = dict(message, headers=[*message.get("headers", ()), (b"x-request-id", rid.encode())])
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as exc:
            log_event(log, "request.crashed", logging.ERROR, exc_info=True, method=scope["method"],
                      path=scope.get("path"), route=route_of(scope))
            if started:
                raise
            # never a stack trace on the wire: the same problem as the application's 500 handler
            body = json.dumps(problem(500, "Internal server error", type(exc).__name__,
                                      instance=scope.get("path"))).encode()
            await send_with_id({"type": "http.response.start", "status": 500,
                                "headers": [(b"content-type", b"application/problem+json"),
                                            (b"content-length", str(len(body)).encode())]})
            await send_with_id({"type": "http.response.body", "body": body})
        finally:
            duration = time.perf_counter() - t0
            route = route_of(scope)
            owner = scope.get("state", {}).get("owner")
            client = scope.get("client")
            if route not in ("/metrics", "/healthz") or status >= 400:
                log_event(log, "request", logging.INFO if status < 500 else logging.ERROR,
                          method=scope["method"], route=route, path=scope.get("path"), status=status,
                          duration_s=round(duration, 6), key_id=_key_id(owner),
                          client=None if client is None else client[0])
            if self.metrics is not None:
                self.metrics.observe_request(scope["method"], route, status, duration)
            request_id_var.reset(token)


def _key_id(owner: str | None) -> str | None:
    """The key id of an owner ``key:<id>`` (``local`` for keyless localhost calls)."""
    if owner is None:
        return None
    return owner.removeprefix("key:")
