"""Request body size limit: bodies over ``max_body_bytes`` are answered with 413 before any parsing."""

from __future__ import annotations

import json
import logging

from worker.execute import problem
from worker.logs import get_logger, log_event

log = get_logger("api")

PROBLEM_JSON = b"application/problem+json"


class BodyLimit:
    """ASGI middleware that refuses request bodies larger than ``limit`` bytes (declared by
    Content-Length or counted while streaming)."""

    def __init__(self, app, limit: int, path_limits: dict[str, int] | None = None):
        self.app = app
        self.limit = int(limit)
        self.path_limits = {k: int(v) for k, v in (path_limits or {}).items()}

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "DELETE", "OPTIONS"):
            return await self.app(scope, receive, send)
        limit = self.path_limits.get(scope.get("path", ""), self.limit)
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    if int(value) > limit:
                        return await self._refuse(scope, send, limit)
                except ValueError:  # not a number: the body is counted while it streams in
                    log_event(log, "request.bad_content_length", logging.INFO, value=value[:40].decode(errors="replace"))
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > limit:
                return await self._refuse(scope, send, limit)
            chunks.append(body)
            if not message.get("more_body", False):
                break
        whole = b"".join(chunks)
        replayed = False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": whole, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)

    async def _refuse(self, scope, send, limit: int):
        setting = "MILLSTAB_MAX_BODY_BYTES" if limit == self.limit else "MILLSTAB_MAX_CAMPAIGN_BYTES"
        body = json.dumps(problem(413, "Request body too large",
                                  f"request bodies are limited to {limit} bytes ({setting})",
                                  "/problems/body-too-large", instance=scope.get("path"))).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", PROBLEM_JSON), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})
