"""Response models of the REST API (OpenAPI documentation and response validation)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from .problems import Problem


class Chunks(BaseModel):
    total: int = Field(description="Units the job was split into (speed chunks of a large lobe request).")
    done: int


class JobStatus(BaseModel):
    """The status of a job."""

    id: str
    kind: str = Field(description='"lobes", "simulate", "identify" or "diagnose".')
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
    kind: Literal["lobes", "simulate", "atlas"] = Field(description="The job the example is a request of "
                                                        "(its submit route: /v1/lobes, /v1/simulations, /v1/atlases).")
    url: str


class IdentificationRequest(BaseModel):
    """An identification job on a stored campaign."""

    model_config = ConfigDict(extra="forbid")

    campaign_id: str = Field(min_length=1, max_length=64, description="Id from POST /v1/campaigns.")


class DiagnosisRequest(BaseModel):
    """A diagnosis job on a stored campaign."""

    model_config = ConfigDict(extra="forbid")

    campaign_id: str = Field(min_length=1, max_length=64, description="Id from POST /v1/campaigns.")


class CampaignSummary(BaseModel):
    """A stored campaign: what it holds."""

    id: str
    title: str
    created_at: str | None = Field(description="ISO 8601, UTC.")
    size_bytes: int = Field(description="Size of the uploaded zip [bytes].")
    sha256: str | None = Field(None, description="SHA-256 of the uploaded zip: its address in the job store, "
                               "where the zip is kept once however many campaigns and jobs use it.")
    cuts: int
    cuts_with_signals: int
    labels: dict[str, int] = Field(description='Cuts per recorded label: "stable", "chatter", "unknown".')
    channels: dict[str, int] = Field(description="How many cuts record each channel.")
    frfs: list[str] = Field(description="One line per FRF: id, direction, lines, frequency range, file.")
    duration_s: list[float] = Field(description="Shortest and longest recording [s] (empty without signals).")
    workpieces: list[str]
    temperatures_degc: list[float] = Field(description="Distinct workpiece temperatures of the cuts [degC].")
    spindle_speed_rpm: list[float | None] = Field(description="Lowest and highest spindle speed of the cuts [rpm].")
    model: dict[str, Any] | None = Field(description="The campaign's nominal model (system + operation), if any.")
    links: dict[str, str]


class CampaignList(BaseModel):
    items: list[CampaignSummary]
