"""`t3 llm show`: the settings each stage would call with, and the isolation its generated code gets."""

import json
from typing import Optional

import typer

from app.composition.configuration import load_configuration
from app.controller.sandbox import isolation_level
from app.llm.cli import describe, resolved_stages


def llm_show(
    stage: list[str] = typer.Option([], "--stage", help="translation | task | time | controller (repeatable)"),
    model: Optional[str] = typer.Option(None, "--model", help="the model a plan request would choose"),
) -> None:
    """Print the settings each configured stage would call with (no network; the API key is never shown)
    and, for the controller stage, the sandbox isolation its generated code runs under on this host."""
    shown = {name: describe(settings) for name, settings in resolved_stages(model, stage, configured_only=True).items()}
    if "controller" in shown:
        bubblewrap = load_configuration().sandbox.bubblewrap
        isolation, warning = isolation_level(bubblewrap)
        shown["controller"]["sandbox"] = {"isolation": isolation, "bubblewrap": bubblewrap, "warning": warning}
    typer.echo(json.dumps(shown, indent=2))
