"""Deployment settings: one object, read from the environment with the prefix ``APU_SERVO_``.

Physics parameters are request data, never settings.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Where the service listens, what it allows, where it keeps jobs."""

    model_config = SettingsConfigDict(env_prefix="APU_SERVO_", extra="ignore")

    host: str = Field("127.0.0.1", description="Address uvicorn binds (0.0.0.0 in Docker).")
    port: int = Field(8000, ge=0, le=65535, description="The one public port.")
    viser_port: int = Field(
        8081, ge=0, le=65535, description="viser's own port, always bound to 127.0.0.1 (0 = any free)."
    )
    viser: bool = Field(True, description="Start the 3D scene (viser) with the app.")
    data_dir: Path = Field(Path("data"), description="Folder of the job database.")
    lessons_dir: Path | None = Field(
        None, description="A folder of lesson files (*.yaml, *.json) offered beside the shipped ones."
    )
    job_db: Path | None = Field(None, description="SQLite path; data_dir/jobs.sqlite3 when unset.")
    dask_scheduler: str | None = Field(
        None, description="tcp://host:port of a Dask scheduler; local process pool when unset."
    )
    job_workers: int = Field(2, ge=1, le=256, description="Processes of the local job pool.")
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
        None, description="If set, the job routes need 'Authorization: Bearer <token>'."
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
    max_streams_per_client: int = Field(4, gt=0, description="Open SSE streams per client address.")

    @property
    def job_db_path(self) -> Path:
        return self.job_db if self.job_db is not None else self.data_dir / "jobs.sqlite3"
