"""Settings shared by the API process and the job workers (``MILLSTAB_*`` environment variables).

The defaults work on one machine with one ``MILLSTAB_DATA_DIR``: embedded mode, job store in
``./millstab-data/jobs.sqlite3``. Setting ``MILLSTAB_BROKER_URL`` switches to the distributed mode,
whose job store is then the broker's Redis (or ``MILLSTAB_STORE_URL``), reachable from workers on
other machines.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Settings of the job store and of job execution, read from ``MILLSTAB_*`` variables."""

    model_config = SettingsConfigDict(env_prefix="MILLSTAB_", extra="ignore", frozen=True)

    data_dir: Path = Field(
        Path("millstab-data"), description="Folder of the job store (SQLite) and of the API keys."
    )
    broker_url: str | None = Field(
        None,
        description="Celery broker (redis://host:port/db). Unset: embedded mode (local workers, no "
        "external service). Set: distributed mode (`millstab worker` processes).",
    )
    store_url: str | None = Field(
        None,
        description="Job store: redis://host:port/db (a durable Redis reachable from every machine) "
        "or sqlite:///path/file.sqlite3. Unset: the broker's Redis in the distributed mode, "
        "MILLSTAB_DATA_DIR/jobs.sqlite3 in the embedded mode.",
    )
    workers: int = Field(
        2, ge=1, le=256, description="Local worker processes of the embedded mode."
    )
    chunk_speeds: int = Field(
        50, ge=1, le=100000,
        description="A lobe request with more spindle speeds than this is split into chunks of "
        "this many speeds that run on several workers in parallel.",
    )
    diagnosis_threads: int = Field(
        1, ge=1, le=64,
        description="Cut simulations a diagnosis job runs at once in its worker (threads; the "
        "simulation kernel releases the GIL) when MILLSTAB_DIAGNOSIS_FANOUT is off. Raise it "
        "where a worker has cores to itself.",
    )
    diagnosis_fanout: bool = Field(
        True,
        description="A diagnosis job hands its cut simulations, in batches of a few cuts, to the "
        "idle workers (embedded and distributed mode), and runs those nobody takes itself. Off: "
        "a diagnosis runs on its own worker (MILLSTAB_DIAGNOSIS_THREADS at once).",
    )
    job_time_limit_s: float = Field(
        3600.0, gt=0, description="Hard time limit of one job chunk [s]; the job fails after it."
    )
    lease_s: float = Field(
        10.0, gt=0.5,
        description="A running chunk whose worker sent no heartbeat for this long is given to "
        "another worker [s].",
    )
    visibility_timeout_s: float = Field(
        3600.0, gt=0,
        description="Redis broker: an unacknowledged task is re-delivered after this long [s] "
        "(besides the lease-based re-dispatch).",
    )
    result_ttl_days: float = Field(
        7.0, gt=0, description="Finished jobs and their results are deleted this long after they finish [days]."
    )
    max_attempts: int = Field(
        3, ge=1, le=100,
        description="A chunk whose worker died this many times while running it (a job that kills "
        "its worker) is not started again: the job fails with the reason.",
    )
    log_format: Literal["json", "text"] = Field(
        "json", description="Log lines on stderr: one JSON object per line, or plain text."
    )
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field(
        "INFO", description="Least severe level that is logged."
    )
    test_kinds: bool = Field(
        False,
        description="Fault tests only: workers also run the test job kinds that crash their worker "
        "or spin without reporting progress. No API route submits them; leave off in production.",
    )

    @field_validator("log_format", "log_level", mode="before")
    @classmethod
    def _case(cls, v, info):
        if isinstance(v, str):
            return v.upper() if info.field_name == "log_level" else v.lower()
        return v

    @property
    def store_path(self) -> Path:
        """The SQLite file of the job store."""
        return self.data_dir / "jobs.sqlite3"

    @property
    def resolved_store_url(self) -> str:
        """Where the job store is: ``MILLSTAB_STORE_URL``, else the broker's Redis (distributed),
        else the SQLite file under the data folder (embedded)."""
        if self.store_url:
            return self.store_url
        if self.broker_url:
            return self.broker_url
        return f"sqlite:///{self.store_path}"

    @property
    def embedded(self) -> bool:
        """True in the embedded mode (no broker configured)."""
        return not self.broker_url
