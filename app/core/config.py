"""Service settings, read once from the environment (prefix `T3_`) and passed in, never imported as a global.

The database URL defaults to a SQLite file in the data folder; `T3_DATABASE_URL` or the conventional
`DATABASE_URL` points the service at PostgreSQL (`postgresql+psycopg://user@host:5432/db`).
"""

from pathlib import Path
from typing import Literal

from pydantic import AliasChoices, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

SQLITE_FILE_NAME = "t3.sqlite"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(
        env_prefix="T3_", extra="ignore", validate_by_name=True, hide_input_in_errors=True
    )

    data_dir: Path = Field(Path("data"), description="folder for the SQLite database and other service files")
    database_url: str | None = Field(
        None,
        validation_alias=AliasChoices("T3_DATABASE_URL", "DATABASE_URL", "database_url"),
        description="SQLAlchemy URL; unset: sqlite:///<data_dir>/t3.sqlite",
    )

    scenarios_dir: Path | None = Field(
        None, description="folder of the scenario files; unset: the repository's scenarios/"
    )
    sandbox_bubblewrap: Literal["auto", "require", "off"] = Field(
        "auto",
        description="bubblewrap isolation of LLM-written controllers: auto (when it works here), require "
        "(refuse to run them without it) or off (resource limits only)",
    )
    sandbox_warm: bool = Field(
        True,
        description="fork each controller run from a warm sandbox process (the same isolation, about 50 ms "
        "less CPU per run); false: a fresh bubblewrap and interpreter per run",
    )

    worker_concurrency: int = Field(4, ge=1, le=256, description="plans one worker process runs at once")
    lease_seconds: float = Field(60.0, gt=0, description="how long a claim stays valid without a heartbeat")
    heartbeat_seconds: float = Field(10.0, gt=0, description="how often a worker renews its leases")
    grace_seconds: float = Field(30.0, ge=0, description="after SIGTERM: time to finish before in-flight plans are re-queued")
    reaper_interval_seconds: float = Field(15.0, gt=0, description="how often a worker re-queues plans with expired leases")
    max_claims: int = Field(3, ge=1, description="a plan whose worker was lost this many times fails instead of re-queueing")
    idle_poll_max_seconds: float = Field(2.0, gt=0, description="longest wait between claims when the queue is empty")
    write_batch_seconds: float = Field(
        0.1, ge=0, le=5.0,
        description="a worker holds a plan's stage, attempt and progress writes up to this long and stores them "
        "in one transaction (0: each at once); a follower sees them that much later",
    )

    api_host: str = Field("127.0.0.1", description="address `t3 serve` binds the API to")
    api_port: int = Field(8000, ge=0, le=65535, description="port of the API (0: any free port)")
    require_api_keys: bool = Field(False, description="refuse requests without a key even while no key exists")
    max_body_bytes: int = Field(65_536, ge=1024, description="largest request body the API accepts (413 above)")
    viewer_url: str | None = Field(None, description="base URL of the replay page; a plan's link adds ?plan=<id>")
    events_poll_seconds: float = Field(0.5, gt=0, description="how often the API checks the plans it streams for new events (one query for all of them)")
    events_heartbeat_seconds: float = Field(15.0, gt=0, description="idle time after which an event stream sends a comment")
    max_poll_wait_seconds: float = Field(
        30.0, ge=0, le=3600,
        description="longest a long-poll of GET /plans/{id} (`Prefer: wait=N` or `?wait=N`) waits for a change (0: never waits)",
    )

    # Operator maxima: a request asking for more is refused with a 422 naming the setting.
    max_stage_tries: int = Field(5, ge=1, le=20, description="largest translation/task/time/controller tries a request may ask for")
    max_restarts: int = Field(3, ge=0, le=10, description="largest `restarts` budget a request may ask for")
    max_llm_calls: int = Field(60, ge=1, le=500, description="largest `max_llm_calls` budget a request may ask for")
    max_deadline_s: float = Field(900.0, gt=0, le=86_400, description="largest `deadline_s` budget a request may ask for")
    max_horizon_s: float = Field(
        1000.0, gt=0, le=3600, description="largest horizon (how far ahead an STL formula looks) a request may have; "
        "every plan is judged on the robot held to its formula's horizon",
    )
    max_trajectory_samples: int = Field(
        12_000, ge=10,
        description="largest trajectory a plan may store; a longer one ends the plan as failed, naming this setting",
    )

    # Operator caps on a scenario a user sends (POST/PUT /scenarios, `t3 scenarios validate`, `t3 plan
    # --scenario-file`): a document over one is refused with a 422 naming the setting.
    max_scenario_bytes: int = Field(32_768, ge=256, description="largest scenario document, in bytes")
    max_scenario_regions: int = Field(64, ge=1, le=10_000, description="most regions a scenario may have")
    max_scenario_rules: int = Field(32, ge=0, le=1000, description="most standing rules a scenario may have")
    max_polygon_vertices: int = Field(128, ge=3, le=100_000, description="most vertices one polygon region may have")
    max_map_size_m: float = Field(200.0, gt=0, le=100_000, description="longest side of a scenario's map bounds, in metres")
    max_robot_v_max: float = Field(10.0, gt=0, le=1000, description="largest robot speed limit (v_max, m/s) a scenario may give")
    max_robot_w_max: float = Field(20.0, gt=0, le=1000, description="largest robot turn-rate limit (w_max, rad/s) a scenario may give")
    min_robot_dt: float = Field(0.01, gt=0, le=1, description="smallest robot time step (dt, s) a scenario may give")

    # Per-key quotas (anonymous callers share one): answered with 429 and Retry-After.
    max_plans_in_flight_per_key: int = Field(20, ge=1, description="queued plus running plans one key may have")
    max_plans_per_minute_per_key: int = Field(60, ge=1, description="plans one key may submit per minute")
    max_event_streams_per_key: int = Field(
        20, ge=1, description="event streams (and waiting long-polls) one key may hold open at once in this process"
    )

    cancel_poll_seconds: float = Field(
        0.2, gt=0, description="how often a worker checks its running plans for cancel requests"
    )
    cancel_grace_seconds: float = Field(
        0.5, ge=0, description="time a cancelled plan's runner gets to stop at a checkpoint before it is stopped"
    )

    viewer_token_secret: SecretStr | None = Field(
        None, description="HMAC secret signing the viewer token in a plan's viewer_url (unset: no token)"
    )
    viewer_token_seconds: float = Field(900.0, gt=0, description="how long a viewer token stays valid")

    @field_validator("database_url")
    @classmethod
    def _normalise_driver(cls, url: str | None) -> str | None:
        if not url:
            return None
        for bare in ("postgres://", "postgresql://"):
            if url.startswith(bare):
                return "postgresql+psycopg://" + url[len(bare):]
        return url

    @model_validator(mode="after")
    def _heartbeat_within_lease(self) -> "Settings":
        if self.heartbeat_seconds >= self.lease_seconds:
            raise ValueError(
                f"T3_HEARTBEAT_SECONDS ({self.heartbeat_seconds}) must be shorter than T3_LEASE_SECONDS "
                f"({self.lease_seconds}), or every lease expires between two heartbeats"
            )
        return self

    @property
    def sqlalchemy_url(self) -> str:
        """The database URL in use: the configured one, or the SQLite file in the data folder."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / SQLITE_FILE_NAME).resolve()}"
