"""Limits on what one caller may ask of the service, each a setting (see docs/service.md):

- ``MILLSTAB_RATE_LIMIT_PER_MINUTE``: requests per minute and API key (keyless calls: per client
  address), a token bucket; beyond it 429 with ``Retry-After``. In the distributed mode the buckets
  live in the job store's Redis, so every API replica draws on the same one; embedded, in the
  process;
- ``MILLSTAB_MAX_ACTIVE_JOBS_PER_KEY``: queued and running jobs per key, checked at submit
  (:class:`app.jobs.JobService`); beyond it 429 with ``Retry-After``;
- ``MILLSTAB_MAX_CAMPAIGN_UNPACKED_BYTES`` and ``MILLSTAB_MAX_CAMPAIGN_MEMBERS``: what an uploaded
  campaign zip may unpack to, checked from the zip's directory before anything is unpacked; 413.

Every refusal is problem+json naming its setting, and stores nothing.
"""

from __future__ import annotations

import asyncio
import hashlib
import io
import json
import logging
import math
import threading
import time
import zipfile

from worker.execute import problem
from worker.logs import get_logger, log_event

from .problems import ApiProblem

log = get_logger("api")


class TokenBucket:
    """``rate_per_minute`` requests per minute per caller, bursts up to the same number."""

    def __init__(self, rate_per_minute: int):
        self.capacity = float(rate_per_minute)
        self.rate_s = rate_per_minute / 60.0
        self._tokens: dict[str, tuple[float, float]] = {}
        self._lock = threading.Lock()

    def take(self, caller: str) -> float:
        """Take one token; returns 0 if granted, else the seconds until one is free."""
        now = time.monotonic()
        with self._lock:
            tokens, last = self._tokens.get(caller, (self.capacity, now))
            tokens = min(self.capacity, tokens + (now - last) * self.rate_s)
            if tokens >= 1.0:
                self._tokens[caller] = (tokens - 1.0, now)
                return 0.0
            self._tokens[caller] = (tokens, now)
            if len(self._tokens) > 100_000:  # forget the callers whose buckets are full again
                full = [k for k, (t, s) in self._tokens.items() if t + (now - s) * self.rate_s >= self.capacity]
                for k in full:
                    del self._tokens[k]
            return (1.0 - tokens) / self.rate_s


class RedisTokenBucket:
    """:class:`TokenBucket` kept in Redis (one hash per caller, updated by one script), shared by
    every API process on that Redis. Where Redis does not answer, the process's own bucket
    decides (logged), so an outage of the store never blocks the read routes."""

    SCRIPT = """
local cap, rate, now = tonumber(ARGV[1]), tonumber(ARGV[2]), tonumber(ARGV[3])
local v = redis.call('HMGET', KEYS[1], 'tokens', 'ts')
local tokens, ts = tonumber(v[1]) or cap, tonumber(v[2]) or now
tokens = math.min(cap, tokens + math.max(now - ts, 0) * rate)
local wait = 0
if tokens >= 1 then tokens = tokens - 1 else wait = (1 - tokens) / rate end
redis.call('HSET', KEYS[1], 'tokens', tostring(tokens), 'ts', tostring(now))
redis.call('EXPIRE', KEYS[1], math.ceil(cap / rate) + 1)
return tostring(wait)
"""

    def __init__(self, rate_per_minute: int, url: str):
        import redis

        self.local = TokenBucket(rate_per_minute)
        self.capacity, self.rate_s = self.local.capacity, self.local.rate_s
        self._r = redis.Redis.from_url(url, socket_timeout=1.0, socket_connect_timeout=1.0)
        self._script = self._r.register_script(self.SCRIPT)

    def take(self, caller: str) -> float:
        try:
            return float(self._script(keys=[f"ratelimit:{caller}"], args=[self.capacity, self.rate_s, time.time()]))
        except Exception as exc:  # noqa: BLE001 - any Redis failure: this process's bucket decides
            log_event(log, "ratelimit.store_unavailable", logging.WARNING, error=f"{type(exc).__name__}: {exc}")
            return self.local.take(caller)


class RateLimit:
    """ASGI middleware: per-caller request rate (``MILLSTAB_RATE_LIMIT_PER_MINUTE``). The caller
    is the X-API-Key (by its hash: the secret is never kept) or, without one, the client address.
    ``/healthz`` and ``/metrics`` (probes of the operator) are not limited."""

    EXEMPT = ("/healthz", "/metrics")

    def __init__(self, app, rate_per_minute: int, redis_url: str | None = None):
        self.app = app
        self.bucket = None
        if rate_per_minute > 0:
            self.bucket = RedisTokenBucket(rate_per_minute, redis_url) if redis_url else TokenBucket(rate_per_minute)
        self.shared = isinstance(self.bucket, RedisTokenBucket)
        self.rate = rate_per_minute

    async def __call__(self, scope, receive, send):
        if self.bucket is None or scope["type"] != "http" or scope.get("path") in self.EXEMPT:
            return await self.app(scope, receive, send)
        key = next((v for k, v in scope.get("headers", ()) if k == b"x-api-key"), None)
        if key is not None:
            caller = "key:" + hashlib.sha256(key).hexdigest()
        else:
            client = scope.get("client")
            caller = "addr:" + (client[0] if client else "?")
        if self.shared:  # a network round trip: off the event loop
            wait_s = await asyncio.to_thread(self.bucket.take, caller)
        else:
            wait_s = self.bucket.take(caller)
        if wait_s <= 0:
            return await self.app(scope, receive, send)
        retry = max(1, math.ceil(wait_s))
        log_event(log, "request.rate_limited", path=scope.get("path"), retry_after_s=retry)
        body = json.dumps(problem(429, "Too many requests", f"more than {self.rate} requests per minute from this "
                                  f"caller (MILLSTAB_RATE_LIMIT_PER_MINUTE); retry in {retry} s",
                                  "/problems/rate-limited", instance=scope.get("path"),
                                  limit="MILLSTAB_RATE_LIMIT_PER_MINUTE")).encode()
        await send({"type": "http.response.start", "status": 429,
                    "headers": [(b"content-type", b"application/problem+json"),
                                (b"content-length", str(len(body)).encode()), (b"retry-after", str(retry).encode())]})
        await send({"type": "http.response.body", "body": body})


def check_campaign_zip(blob: bytes, max_unpacked_bytes: int, max_members: int) -> None:
    """Refuse (413) a zip whose directory declares more members or more unpacked bytes than
    allowed; a blob that is not a zip is left to the campaign reader (422)."""
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as zf:
            infos = zf.infolist()
    except zipfile.BadZipFile:
        return
    members = sum(1 for i in infos if not i.is_dir())
    if members > max_members:
        raise ApiProblem(413, "Campaign too large", f"the zip holds {members} files, at most {max_members} are "
                         "accepted (MILLSTAB_MAX_CAMPAIGN_MEMBERS)", "/problems/campaign-too-large",
                         limit="MILLSTAB_MAX_CAMPAIGN_MEMBERS")
    total = sum(i.file_size for i in infos)
    if total > max_unpacked_bytes:
        raise ApiProblem(413, "Campaign too large", f"the zip unpacks to {total} bytes, at most {max_unpacked_bytes} "
                         "are accepted (MILLSTAB_MAX_CAMPAIGN_UNPACKED_BYTES)", "/problems/campaign-too-large",
                         limit="MILLSTAB_MAX_CAMPAIGN_UNPACKED_BYTES")
