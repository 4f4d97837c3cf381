"""Deployment settings: one object, read from the environment with the prefix ``APU_SERVO_``.

Physics parameters are request data, never settings.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    """The per-user data folder: ``$XDG_DATA_HOME/apu-servo``, else ``~/.local/share/apu-servo``.

    Not the working directory: two servers started from different folders find the same jobs,
    and two servers on one data dir share it safely (each job is held under a lease, see
    ``server/jobs.py``)."""
    xdg = os.environ.get("XDG_DATA_HOME")
    root = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share"
    return root / "apu-servo"


class Settings(BaseSettings):
    """Where the service listens, what it allows, where it keeps jobs."""

    model_config = SettingsConfigDict(env_prefix="APU_SERVO_", extra="ignore")

    host: str = Field("127.0.0.1", description="Address uvicorn binds (0.0.0.0 in Docker).")
    port: int = Field(8000, ge=0, le=65535, description="The one public port.")
    viser_port: int = Field(
        0,
        ge=0,
        le=65535,
        description="viser's internal port, always on 127.0.0.1 (0, the default: a free one, so that "
        "two servers on one host need only different --port).",
    )
    viser: bool = Field(True, description="Start the 3D scene (viser) with the app.")
    data_dir: Path = Field(
        default_factory=default_data_dir,
        description="Folder of the job database ($XDG_DATA_HOME/apu-servo or ~/.local/share/apu-servo).",
    )
    lessons_dir: Path | None = Field(
        None, description="A folder of lesson files (*.yaml, *.json) offered beside the shipped ones."
    )
    job_db: Path | None = Field(None, description="SQLite path; data_dir/jobs.sqlite3 when unset.")
    dask_scheduler: str | None = Field(
        None, description="tcp://host:port of a Dask scheduler; local process pool when unset."
    )
    job_workers: int = Field(2, ge=1, le=256, description="Processes of the local job pool.")
    job_lease_s: float = Field(
        30.0,
        ge=0.5,
        le=3600,
        description="A server holds the job it runs under a lease this long, renewed every third of it; "
        "another server on the same data dir takes the job over only once the lease has expired.",
    )
    job_retention_days: float | None = Field(
        None, gt=0, description="Finished jobs older than this (days) are removed with their results."
    )
    job_retention_count: int | None = Field(
        None, ge=0, description="At most this many finished jobs are kept (the newest), with their results."
    )
    job_batch_cases: int = Field(
        0,
        ge=0,
        le=10_000,
        description="Cases per worker task (0 = automatic: about four tasks per worker, at most 256 cases).",
    )
    cors_origins: list[str] = Field(
        default_factory=list, description="Origins allowed by CORS (none: CORS off)."
    )
    allowed_hosts: list[str] = Field(
        default_factory=lambda: ["127.0.0.1", "localhost"],
        description="Host header values the server answers (others get 400: DNS rebinding); "
        "'*.example.org' matches subdomains, '*' any host. Add the name or address a LAN reaches "
        "the server by (docs/reliability.md).",
    )
    allowed_origins: list[str] = Field(
        default_factory=list,
        description="Extra Origins allowed on websockets (the server's own host is always allowed).",
    )
    api_token: str | None = Field(
        None,
        description="If set, every route but GET /api/health needs 'Authorization: Bearer <token>' or "
        "the login cookie of POST /api/login (docs/api.md). Set but empty is a start-up error.",
    )
    max_auth_failures: int = Field(
        10, gt=0, description="Wrong tokens per client address per minute; more are refused with 429."
    )
    forwarded_allow_ips: list[str] = Field(
        default_factory=list,
        description="Addresses of the reverse proxies whose X-Forwarded-For and X-Forwarded-Proto are "
        "trusted (uvicorn's forwarded_allow_ips); none by default: the client is the socket's peer.",
    )
    max_t_end: float = Field(60.0, gt=0, description="Longest simulated time of one run (s).")
    max_samples: int = Field(100_000, gt=0, description="Most output samples of one run.")
    max_cases: int = Field(100_000, gt=0, description="Most cases in one job.")
    max_concurrent_runs: int = Field(
        8, gt=0, description="Simulations running at once; more are refused with 503."
    )
    max_body_bytes: int = Field(1_000_000, gt=0, description="Largest request body.")
    run_wall_time: float = Field(20.0, gt=0, description="Wall-time budget of one run (s).")
    max_stream_wall_time: float = Field(
        600.0,
        gt=0,
        description="Longest a paced stream may play (t_end / pace, s); a slower pace is refused with 422.",
    )
    live_rate_hz: float = Field(60.0, gt=0, le=240, description="Live-session state rate.")
    max_live_sessions: int = Field(50, gt=0, description="Live sessions at once.")
    max_ws_message_bytes: int = Field(16_384, gt=0, description="Largest websocket message.")
    max_ws_messages_per_s: float = Field(100.0, gt=0, description="Websocket messages per second per client.")
    max_presentations: int = Field(
        20, gt=0, description="Presentations (presenter mode) at once; more are refused with 503."
    )
    max_streams_per_client: int = Field(4, gt=0, description="Open SSE streams per client address.")
    # connection-level limits (server/serving.py): answered before a request reaches the app
    max_header_bytes: int = Field(
        32_768, ge=1024, description="Largest request head (request line and headers, bytes); past it: 431."
    )
    max_headers: int = Field(100, ge=1, description="Most header fields in one request; past it: 431.")
    header_timeout: float = Field(
        10.0, gt=0, description="Time for a request head to arrive, from its first byte (s); past it: 408."
    )
    body_timeout: float = Field(
        10.0, gt=0, description="Longest pause between bytes of a request body (s); past it: 408."
    )
    max_connections: int = Field(
        500,
        ge=1,
        description="Open connections (HTTP and websocket) at once; past it a new one gets 503 and is "
        "closed. Keep it below the process's file-descriptor limit (ulimit -n).",
    )

    @field_validator("api_token")
    @classmethod
    def _token_not_empty(cls, v: str | None) -> str | None:
        if v is None:
            return None
        if not v.strip():
            raise ValueError(
                "APU_SERVO_API_TOKEN is set but empty: set a token, or unset the variable to run "
                "without one (an empty token never means 'auth off')"
            )
        return v.strip()

    @property
    def job_db_path(self) -> Path:
        return self.job_db if self.job_db is not None else self.data_dir / "jobs.sqlite3"


def proxy_options(settings: Settings) -> dict[str, Any]:
    """uvicorn's proxy keywords: X-Forwarded-* are read only from ``forwarded_allow_ips``.

    uvicorn's own default trusts them from 127.0.0.1, so any local client (or a page's fetch on the
    same host) could name itself another address and escape the per-client limits.
    """
    if not settings.forwarded_allow_ips:
        return {"proxy_headers": False}
    return {"proxy_headers": True, "forwarded_allow_ips": list(settings.forwarded_allow_ips)}
