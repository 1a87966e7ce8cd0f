"""`t3 view`: the replay page on its own, reading the configured database (read-only)."""

from __future__ import annotations

import logging
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer

from app.core.config import Settings
from app.storage import Database
from app.storage.db import redacted_url
from app.storage.migrate import current_revision

DEFAULT_PORT = 8080


def view(
    host: Annotated[str, typer.Option(help="address to bind; 0.0.0.0 exposes the page to the network")] = "127.0.0.1",
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="port (0: any free one); a taken port moves to the next")
    ] = DEFAULT_PORT,
    data_dir: Annotated[
        Path | None, typer.Option(help="data folder (SQLite file t3.sqlite); default: T3_DATA_DIR or ./data")
    ] = None,
    poll_seconds: Annotated[float, typer.Option(min=0.05, help="how often the page checks for new attempts")] = 1.0,
) -> None:
    """Serve the replay page: scenarios, every attempt of a plan, the trajectory replayed."""
    from app.viewer.server import ViewerServer
    from app.viewer.source import DatabasePlanSource

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    settings = Settings(data_dir=data_dir) if data_dir is not None else Settings()
    url = settings.sqlalchemy_url
    if current_revision(url) is None:
        typer.echo(f"database {redacted_url(url)} has no T3 schema yet: run `t3 migrate` first", err=True)
        raise typer.Exit(2)
    database = Database.from_url(url)
    source = DatabasePlanSource(database)
    secret = settings.viewer_token_secret.get_secret_value() if settings.viewer_token_secret else None
    if secret is None and (settings.require_api_keys or source.active_api_keys()):
        typer.echo(
            "warning: API keys are in use but T3_VIEWER_TOKEN_SECRET is not set: the page cannot check plan links "
            "and shows no plan; give the API and `t3 view` the same T3_VIEWER_TOKEN_SECRET", err=True,
        )
    viewer = ViewerServer(source, host=host, port=port, poll_seconds=poll_seconds,
                          scenarios_folder=settings.scenarios_dir, token_secret=secret,
                          require_keys=settings.require_api_keys)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    viewer.start()
    moved = f" (port {port} was taken)" if port not in (0, viewer.port) else ""
    typer.echo(f"T3 replay page at {viewer.url}{moved}; database {redacted_url(url)}", err=True)
    try:
        stop.wait()
    finally:
        viewer.stop()
        database.dispose()


def register(cli: typer.Typer) -> None:
    cli.command("view")(view)
