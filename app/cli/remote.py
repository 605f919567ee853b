"""``--server URL``: run a command's job on a millstab service instead of in this process.

The request is validated here first (the same messages as a local run), then submitted; the
progress bar follows the job's server-sent events; the result is written as a local run writes
it. The API key comes from ``MILLSTAB_API_KEY`` (a service on this machine in the embedded mode
needs none).
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import EXIT_FAILURE, EXIT_INVALID, ProgressBar, fail

SERVER_HELP = ("Run the job on this millstab service (e.g. http://127.0.0.1:8000) instead of here; "
               "the API key is read from MILLSTAB_API_KEY.")


def server_option() -> Optional[str]:
    return typer.Option(None, "--server", metavar="URL", help=SERVER_HELP)


def _fail_from(exc: Exception, server: str) -> None:
    import httpx

    from ..client import ServiceError

    if isinstance(exc, ServiceError):
        code = EXIT_INVALID if exc.status in (400, 404, 413, 415, 422) else EXIT_FAILURE
        fail(f"{server}: {exc.describe()}", code)
    if isinstance(exc, httpx.HTTPError):
        fail(f"cannot reach the service at {server} ({type(exc).__name__}: {exc})", EXIT_FAILURE)
    raise exc


def run_remote(server: str, kind: str, request: dict, label: str) -> dict:
    """Submit ``request`` as a ``kind`` job on ``server``, follow it with a progress bar, and
    return its result; service errors exit 2 (the request) or 1 (the job or the service)."""
    import httpx

    from ..client import Client, ServiceError

    bar = ProgressBar(label)
    try:
        with Client(server) as client:
            return client.run(kind, request, progress=bar)
    except (ServiceError, httpx.HTTPError) as exc:
        bar.close()
        _fail_from(exc, server)
    finally:
        bar.close()


def run_remote_on_campaign(server: str, kind: str, campaign: Path, label: str) -> dict:
    """Upload ``campaign`` (folder or zip), run a ``kind`` job on it, delete the upload again,
    and return the report."""
    import httpx

    from ..client import Client, ServiceError

    bar = ProgressBar(label)
    try:
        with Client(server) as client:
            summary = client.upload_campaign(campaign)
            try:
                return client.run(kind, {"campaign_id": summary["id"]}, progress=bar)
            finally:
                client.delete_campaign(summary["id"])
    except (ServiceError, httpx.HTTPError) as exc:
        bar.close()
        _fail_from(exc, server)
    finally:
        bar.close()
