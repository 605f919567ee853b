"""Request dependencies: who is calling (API keys) and the shared services."""

from __future__ import annotations

import ipaddress

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader

from ..jobs import JobService
from .problems import ApiProblem
from .settings import ApiSettings

api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="An API key from `millstab keys create`.")

LOCAL_OWNER = "local"


def get_service(request: Request) -> JobService:
    return request.app.state.service


def get_settings(request: Request) -> ApiSettings:
    return request.app.state.settings


def _loopback(host: str | None) -> bool:
    if not host:
        return False
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _proxied(request: Request, settings: ApiSettings) -> bool:
    """Whether the request may come through a reverse proxy (``MILLSTAB_TRUSTED_PROXIES``): it
    carries forwarding headers, or a proxy on this host is trusted, so a loopback peer may be
    that proxy relaying anyone. Such a request is never a keyless localhost call."""
    if any(h in request.headers for h in ("forwarded", "x-forwarded-for", "x-real-ip")):
        return True
    return any(_loopback(p.split("/")[0]) for p in settings.trusted_proxy_list)


def get_owner(
    request: Request,
    key: str | None = Depends(api_key_header),
    service: JobService = Depends(get_service),
    settings: ApiSettings = Depends(get_settings),
) -> str:
    """The owner of the request: the API key's id, or ``local`` for keyless localhost calls in
    the embedded mode. A key sees only its own jobs."""
    if key:
        owner = service.store.owner_of_key(key)
        if owner is None:
            raise ApiProblem(401, "Unauthorized", "unknown or revoked API key", "/problems/unauthorized",
                             headers={"WWW-Authenticate": "ApiKey"})
        request.state.owner = owner  # for the request's log line
        return owner
    client = request.client.host if request.client else None
    if settings.embedded and settings.keyless_localhost and _loopback(client) and not _proxied(request, settings):
        request.state.owner = LOCAL_OWNER
        return LOCAL_OWNER
    raise ApiProblem(401, "Unauthorized", "an X-API-Key header is required (create one with `millstab keys create`)",
                     "/problems/unauthorized", headers={"WWW-Authenticate": "ApiKey"})
