"""Response models of the REST API (OpenAPI documentation and response validation)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from .problems import Problem


class Chunks(BaseModel):
    total: int = Field(description="Units the job was split into (speed chunks of a large lobe request).")
    done: int


class JobStatus(BaseModel):
    """The status of a job."""

    id: str
    kind: str = Field(description='"lobes" or "simulate".')
    state: Literal["queued", "running", "succeeded", "failed", "cancelled"]
    progress: float = Field(ge=0, le=1, description="Fraction done, 0..1.")
    chunks: Chunks
    created_at: str | None = Field(description="ISO 8601, UTC.")
    started_at: str | None
    finished_at: str | None
    updated_at: str | None
    error: Problem | None = Field(description="Why the job failed (problem details).")
    links: dict[str, str]


class JobList(BaseModel):
    items: list[JobStatus]
    total: int
    limit: int
    offset: int
    next: str | None = Field(description="URL of the next page, null on the last one.")


class Health(BaseModel):
    status: Literal["ok"]
    mode: Literal["embedded", "distributed"]
    pickup_s: float = Field(description="Seconds from queuing the probe job to its completion by a worker.")


class ExampleInfo(BaseModel):
    name: str
    kind: Literal["lobes", "simulate"]
    url: str
