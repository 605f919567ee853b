"""Settings of the API process (``MILLSTAB_*`` environment variables).

Everything the workers also need is in :class:`worker.config.Settings`; this class adds
what only the API reads.
"""

from __future__ import annotations

from pydantic import Field

from worker.config import Settings


class ApiSettings(Settings):
    """Settings of the REST API and dashboard."""

    max_body_bytes: int = Field(
        2 * 1024 * 1024, ge=1024, description="Largest accepted request body [bytes]; larger bodies get 413."
    )
    max_campaign_bytes: int = Field(
        50 * 1024 * 1024, ge=1024,
        description="Largest accepted campaign zip (POST /v1/campaigns) [bytes]; larger uploads get 413.",
    )
    keyless_localhost: bool = Field(
        True,
        description="Embedded mode only: accept requests without an API key from 127.0.0.1/::1 "
        "(they share the owner 'local'). Requests from elsewhere always need a key; the "
        "distributed mode always needs keys.",
    )
    health_timeout_s: float = Field(
        10.0, gt=0, description="GET /healthz fails when no worker has run its probe job within this time [s]."
    )
    page_size_max: int = Field(100, ge=1, le=10000, description="Largest page of GET /v1/jobs.")
    rate_limit_per_minute: int = Field(
        1200, ge=0,
        description="Requests per minute and API key (keyless calls: per client address) that the "
        "service accepts (in the distributed mode counted in the job store's Redis, over every API "
        "replica); more get 429 with Retry-After. 0: no limit.",
    )
    max_active_jobs_per_key: int = Field(
        50, ge=0,
        description="Queued and running jobs one API key may have; a submit beyond gets 429 with "
        "Retry-After. 0: no limit.",
    )
    max_campaign_unpacked_bytes: int = Field(
        2 * 1024**3, ge=1024,
        description="Largest total size of the files inside an uploaded campaign zip [bytes]; larger gets 413.",
    )
    max_campaign_members: int = Field(
        10000, ge=1, description="Most files inside an uploaded campaign zip; more gets 413."
    )
    trusted_proxies: str = Field(
        "",
        description="Comma-separated addresses of reverse proxies whose X-Forwarded-For names the client. "
        "A request that carries forwarding headers, or comes from a listed proxy on this host, "
        "is never a keyless localhost call.",
    )

    @property
    def trusted_proxy_list(self) -> list[str]:
        return [p.strip() for p in self.trusted_proxies.split(",") if p.strip()]
