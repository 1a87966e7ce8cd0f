"""The `t3 llm` group: `t3 llm check` (one probe per distinct stage configuration) and the helpers of
`t3 llm show`.

`t3 llm show` (the resolved per-stage settings, key redacted) is added to this group by the composition
root, because it also reports the sandbox the controller stage's generated code runs in."""

import asyncio
import json
from collections.abc import Callable
from typing import Any, Optional, TypeVar

import typer
from pydantic import BaseModel, ValidationError

from app.core.prompts import prompt_text
from app.llm._client import LlmClient, LlmReply
from app.llm._endpoints import MAX_PLAUSIBLE_CHARS_PER_TOKEN
from app.llm._errors import LlmConfigError, LlmError
from app.llm._settings import STAGES, LlmSettings, ModelSettings

T = TypeVar("T")

llm_cli = typer.Typer(help="The LLM endpoints the planners use (T3_LLM_* settings).", no_args_is_help=True, rich_markup_mode=None)

# The largest prompt each stage sends, in tokens at about three characters a token: its first prompt on the
# largest built-in scenario (chip: translation 6,167 characters, task 9,443, time 7,025; the controller
# 3,956) plus a full history of refused tries (app.dialogue.HISTORY_TOKENS, 6,000).
PROBE_PROMPT_TOKENS: dict[str, int] = {"translation": 8100, "task": 9200, "time": 8400, "controller": 7400}
_PROBE_CHARS_PER_TOKEN = 3
_QUESTION = 'Reply with the JSON object {"ok": true} and nothing else.'


def probe_messages(prompt_tokens: int) -> list[dict[str, str]]:
    """A connectivity check of about `prompt_tokens` tokens: our prompts' own text, repeated, then the question."""
    text = "\n\n".join(prompt_text(name) for name in ("system", "stl_primer", "task", "time", "controller"))
    wanted = prompt_tokens * _PROBE_CHARS_PER_TOKEN - len(_QUESTION)
    filler = (text * (wanted // len(text) + 1))[: max(0, wanted)]
    return [
        {"role": "system", "content": "You answer connectivity checks. The text before the question is padding."},
        {"role": "user", "content": f"{filler}\n\n{_QUESTION}"},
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
        return {name: settings.for_stage(name, model) for name in chosen}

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
        **settings.model_dump(exclude={"base_url", "model", "api_key", "stage"}),
    }


def _configurations(resolved: dict[str, ModelSettings]) -> list[list[str]]:
    """The stages grouped by configuration: stages whose settings are the same (but for the stage) share a probe."""
    groups: dict[str, list[str]] = {}
    for name, settings in resolved.items():
        key = json.dumps(describe(settings) | {"api_key": bool(settings.api_key)}, sort_keys=True, default=str)
        groups.setdefault(key, []).append(name)
    return list(groups.values())


def _probe_result(reply: LlmReply, asked_tokens: int, asked_chars: int) -> dict[str, Any]:
    result: dict[str, Any] = dict(
        ok=reply.parsed is not None, mode=reply.mode, parameters=reply.parameters, notes=reply.notes,
        latency_s=round(reply.latency_s, 3), prompt_tokens=reply.calls[-1].prompt_tokens,
        completion_tokens=reply.calls[-1].completion_tokens, http_calls=len(reply.calls),
        reasoning=reply.reasoning is not None, error=reply.parse_error,
    )
    counted = result["prompt_tokens"]
    if counted and asked_chars / counted > MAX_PLAUSIBLE_CHARS_PER_TOKEN:
        result.update(ok=False, error=(
            f"the endpoint counted {counted} prompt tokens for a prompt of about {asked_tokens}: it kept only part "
            "of it, as Ollama does with a prompt longer than its context (4096 tokens by default on smaller GPUs). "
            "Raise the context: OLLAMA_CONTEXT_LENGTH=16384 for `ollama serve`, or num_ctx in a Modelfile"
        ))
    return result


def _summary(result: dict) -> str:
    parameters = result["parameters"]
    token_name = "max_completion_tokens" if "max_completion_tokens" in parameters else "max_tokens"
    sent = [f"{token_name} = {parameters.get(token_name)}"]
    sent += [f"{name} = {parameters[name]}" if name in parameters else f"no {name}" for name in ("temperature", "top_p")]
    sent.append("streamed" if parameters.get("stream") else "not streamed")
    return (
        f"mode {result['mode']}; sends {', '.join(sent)}; probe of {result['probe_prompt_tokens']} prompt tokens: "
        f"{result['prompt_tokens']}+{result['completion_tokens']} tokens in {result['latency_s']:.3f} s"
        + (", with reasoning" if result["reasoning"] else "")
    )


@llm_cli.command("check")
def check(
    stage: list[str] = typer.Option([], "--stage", help="translation | task | time | controller (repeatable)"),
    model: Optional[str] = typer.Option(None, "--model", help="check this model instead of the configured ones"),
    prompt_tokens: Optional[int] = typer.Option(
        None, "--prompt-tokens", min=1, metavar="N",
        help="probe with a prompt of about N tokens (default: the stage's largest prompt)",
    ),
    as_json: bool = typer.Option(False, "--json", help="print the results as JSON"),
) -> None:
    """Probe each distinct stage configuration with its own max_tokens and a prompt of its real size; exit 1 if any fails.

    Reports the structured-output mode and the parameters each configuration's requests will use, and what
    the client had to change to get there (a clamped max_tokens, a parameter the endpoint refuses).
    """
    resolved = resolved_stages(read_or_exit(LlmSettings), model, stage, configured_only=True)

    async def run() -> list[dict]:
        results = []
        async with LlmClient() as client:
            for names in _configurations(resolved):
                settings = resolved[names[0]]
                size = prompt_tokens or max(PROBE_PROMPT_TOKENS[name] for name in names)
                messages = probe_messages(size)
                result: dict = {"stages": names, "base_url": settings.base_url, "model": settings.model,
                                "probe_prompt_tokens": size}
                try:
                    reply = await client.request(messages, settings, _CheckReply)
                except LlmError as exc:
                    result.update(ok=False, error=_without_endpoint(str(exc), settings))
                else:
                    result.update(_probe_result(reply, size, sum(len(m["content"]) for m in messages)))
                results.append(result)
        return results

    results = asyncio.run(run())
    if as_json:
        typer.echo(json.dumps(results, indent=2))
    else:
        for result in results:
            where = f"{', '.join(result['stages'])}: {result['model']} at {result['base_url']}"
            if result["ok"]:
                typer.echo(f"ok    {where}\n      {_summary(result)}")
            else:
                typer.echo(f"FAIL  {where}  {result['error']}")
            for note in result.get("notes", []):
                typer.echo(f"      note: {note}")
    if not all(result["ok"] for result in results):
        raise typer.Exit(1)
