"""Settings for talking to a `ScriptedLlmServer` in tests: tiny backoffs, short timeouts."""

from typing import Any

from app.llm import ModelSettings
from app.llm.testing import ScriptedLlmServer


def fast_settings(server: ScriptedLlmServer | str, **overrides: Any) -> ModelSettings:
    """`ModelSettings` for a scripted server (or base URL) whose retries wait milliseconds, not seconds."""
    base_url = server if isinstance(server, str) else server.base_url
    fields: dict[str, Any] = {
        "base_url": base_url,
        "model": "scripted-model",
        "timeout_s": 5.0,
        "max_retries": 2,
        "backoff_s": 0.001,
        "backoff_max_s": 0.01,
        "retry_after_max_s": 2.0,
    }
    return ModelSettings(**{**fields, **overrides})
