"""The `t3 llm` group: `t3 llm check` (one tiny call per endpoint) and the helpers of `t3 llm show`.

`t3 llm show` (the resolved per-stage settings, key redacted) is added to this group by the composition
root, because it also reports the sandbox the controller stage's generated code runs in."""

import asyncio
import json
from collections.abc import Callable
from typing import Optional, TypeVar

import typer
from pydantic import BaseModel, ValidationError

from app.llm._client import LlmClient
from app.llm._errors import LlmConfigError, LlmError
from app.llm._settings import STAGES, LlmSettings, ModelSettings

T = TypeVar("T")

llm_cli = typer.Typer(help="The LLM endpoints the planners use (T3_LLM_* settings).", no_args_is_help=True, rich_markup_mode=None)

_CHECK_MESSAGES = [
    {"role": "system", "content": "You answer connectivity checks."},
    {"role": "user", "content": 'Reply with the JSON object {"ok": true} and nothing else.'},
]


class _CheckReply(BaseModel):
    ok: bool


def register(cli: typer.Typer) -> None:
    cli.add_typer(llm_cli, name="llm")


def read_or_exit(read: Callable[[], T]) -> T:
    """`read()` (settings from the environment); settings it refuses are one error line and exit 2."""
    try:
        return read()
    except (LlmConfigError, ValidationError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None


def resolved_stages(
    settings: LlmSettings, model: str | None, stages: list[str], configured_only: bool = False
) -> dict[str, ModelSettings]:
    """The settings of `stages` (all, or only the configured ones) for `model`; bad settings exit 2."""

    def resolve() -> dict[str, ModelSettings]:
        chosen = stages or [name for name in STAGES if settings.stage_configured(name) or not configured_only]
        if not chosen:
            raise LlmConfigError("no stage has an LLM endpoint: set T3_LLM_BASE_URL and T3_LLM_MODEL")
        return {name: settings.for_stage(name, model) for name in chosen}  # type: ignore[arg-type]

    return read_or_exit(resolve)


def _without_endpoint(error: str, settings: ModelSettings) -> str:
    """The error without its leading "<model> at <base_url>": the check's line names the endpoint already."""
    return error.removeprefix(f"{settings.model} at {settings.base_url} ")


def describe(settings: ModelSettings) -> dict:
    """A stage's settings as shown to people: the API key only as set or none."""
    return {
        "base_url": settings.base_url,
        "model": settings.model,
        "api_key": "set" if settings.api_key else "none",
        **settings.model_dump(exclude={"base_url", "model", "api_key"}),
    }


@llm_cli.command("check")
def check(
    stage: list[str] = typer.Option([], "--stage", help="translation | task | time | controller (repeatable)"),
    model: Optional[str] = typer.Option(None, "--model", help="check this model instead of the configured ones"),
    as_json: bool = typer.Option(False, "--json", help="print the results as JSON"),
) -> None:
    """Send one tiny structured request to each distinct endpoint and model; exit 1 if any fails."""
    resolved = resolved_stages(read_or_exit(LlmSettings), model, stage, configured_only=True)
    endpoints: dict[tuple[str, str], list[str]] = {}
    for name, settings in resolved.items():
        endpoints.setdefault((settings.base_url, settings.model), []).append(name)

    async def run() -> list[dict]:
        results = []
        async with LlmClient() as client:
            for names in endpoints.values():
                settings = resolved[names[0]]
                result: dict = {"stages": names, "base_url": settings.base_url, "model": settings.model}
                try:
                    reply = await client.request(_CHECK_MESSAGES, settings, _CheckReply)
                except LlmError as exc:
                    result.update(ok=False, error=_without_endpoint(str(exc), settings))
                else:
                    result.update(
                        ok=reply.parsed is not None, mode=reply.mode, latency_s=round(reply.latency_s, 3),
                        prompt_tokens=reply.prompt_tokens, completion_tokens=reply.completion_tokens,
                        http_calls=len(reply.calls), reasoning=reply.reasoning is not None,
                        error=reply.parse_error,
                    )
                results.append(result)
        return results

    results = asyncio.run(run())
    if as_json:
        typer.echo(json.dumps(results, indent=2))
    else:
        for result in results:
            where = f"{', '.join(result['stages'])}: {result['model']} at {result['base_url']}"
            if result["ok"]:
                typer.echo(
                    f"ok    {where}  mode {result['mode']}, {result['latency_s']:.3f} s, "
                    f"{result['prompt_tokens']}+{result['completion_tokens']} tokens"
                    + (", with reasoning" if result["reasoning"] else "")
                )
            else:
                typer.echo(f"FAIL  {where}  {result['error']}")
    if not all(result["ok"] for result in results):
        raise typer.Exit(1)
