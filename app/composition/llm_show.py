"""`t3 llm show`: the settings each stage would call with, and the isolation its generated code gets."""

import json
from typing import Optional

import typer

from app.composition.configuration import load_configuration
from app.controller.sandbox import isolation_level
from app.llm.cli import describe, read_or_exit, resolved_stages


def llm_show(
    stage: list[str] = typer.Option([], "--stage", help="translation | task | time | controller (repeatable)"),
    model: Optional[str] = typer.Option(None, "--model", help="the model a plan request would choose"),
) -> None:
    """Print the settings each configured stage would call with (no network; the API key is never shown)
    and, for the controller stage, the sandbox isolation its generated code runs under on this host."""
    configuration = read_or_exit(load_configuration)
    stages = resolved_stages(configuration.llm, model, stage, configured_only=True)
    shown = {name: describe(settings) for name, settings in stages.items()}
    if "controller" in shown:
        bubblewrap = configuration.sandbox.bubblewrap
        isolation, warning = isolation_level(bubblewrap)
        shown["controller"]["sandbox"] = {"isolation": isolation, "bubblewrap": bubblewrap, "warning": warning}
    typer.echo(json.dumps(shown, indent=2))
