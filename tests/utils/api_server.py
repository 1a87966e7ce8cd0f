"""A real API server for a test: uvicorn on a free loopback port over a fresh migrated SQLite
database, and the settings it runs with."""

import shutil
import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx2
import uvicorn
import yaml
from fastapi import FastAPI

from app.api.problems import ProblemH11Protocol
from app.composition import Configuration, api_app
from app.core.config import SQLITE_FILE_NAME, Settings
from app.core.paths import SCENARIOS_DIR
from app.llm import LlmSettings
from app.storage.db import Database
from app.storage.migrate import upgrade


NO_LLM = LlmSettings(base_url=None, model=None, api_key=None)


@dataclass
class LiveServer:
    url: str
    settings: Settings
    database: Database
    app: FastAPI  # for tests that wait on its counters (e.g. `app.state.event_hub`)

    def client(self, **kwargs) -> httpx2.Client:
        return httpx2.Client(base_url=self.url, timeout=10.0, **kwargs)


@contextmanager
def live_server(settings: Settings, *, llm_settings: LlmSettings = NO_LLM, migrate: bool = True) -> Iterator[LiveServer]:
    if migrate:
        upgrade(settings.sqlalchemy_url)
    database = Database.from_settings(settings)
    app = api_app(Configuration.of(settings, llm_settings), database)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    config = uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=2, lifespan="on", http=ProblemH11Protocol)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    try:
        for _ in range(500):
            if server.started:
                break
            if not thread.is_alive():
                raise RuntimeError("the API server thread died while starting")
            threading.Event().wait(0.01)
        else:
            raise RuntimeError("the API server did not start within 5 s")
        yield LiveServer(f"http://127.0.0.1:{port}", settings, database, app)
    finally:
        server.should_exit = True
        thread.join(timeout=10)
        database.dispose()
        sock.close()


def copy_scenario(folder: Path, source: str, name: str) -> Path:
    """`folder` holding only the repository's scenario `source`, renamed `name`; returns the folder."""
    folder.mkdir(parents=True, exist_ok=True)
    data = yaml.safe_load((SCENARIOS_DIR / f"{source}.yaml").read_text())
    (folder / f"{name}.yaml").write_text(yaml.safe_dump({**data, "name": name}, sort_keys=False))
    return folder


def make_settings(tmp_path: Path, **overrides) -> Settings:
    values = dict(
        data_dir=tmp_path / "data",
        database_url=None,
        events_poll_seconds=0.05,
        events_heartbeat_seconds=0.3,
        viewer_url="http://127.0.0.1:8080/",
    )
    values.update(overrides)
    return Settings(**values)


def fresh_settings(tmp_path: Path, template: Path, **overrides) -> Settings:
    """Settings whose data folder holds a copy of the migrated template database."""
    settings = make_settings(tmp_path, **overrides)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(template, settings.data_dir / SQLITE_FILE_NAME)
    return settings


CONFIGURED_LLM = LlmSettings(base_url="http://127.0.0.1:9/v1", model="scripted-model", api_key=None)
