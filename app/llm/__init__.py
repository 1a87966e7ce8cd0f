"""The LLM seam: per-stage settings, an OpenAI-compatible client, local structured output, a scripted fake.

    settings = LlmSettings().for_stage("task", model_override=request.model)
    async with LlmClient() as llm:
        reply = await llm.request(messages, settings, output_type=TaskPlan)
        reply.parsed or reply.parse_error   # validated instance, or a message to send back

Replies stream; `request(..., progress=ReplyProgress())` counts their tokens as they come. The client
learns per endpoint and model what it refuses (parameters, token limits, formats) and adjusts; keep one
client per process (per event loop) so that every plan there shares what it learned.

Errors (see `app.llm._errors`): `LlmError` > `LlmConfigError`, `LlmUnavailable`, `LlmRequestError`.
Model doubles for tests and benchmarks are in `app.llm.testing` (imported explicitly: it loads a web server).
"""

from app.llm._client import LlmClient, LlmReply
from app.llm._errors import LlmConfigError, LlmError, LlmRequestError, LlmUnavailable, redact
from app.llm._settings import LlmSettings, LlmStage, ModelSettings, StageOverrides, StructuredOutputMode
from app.llm._stream import ReplyProgress
from app.llm._structured import locate_answer, parse_structured, split_reasoning

__all__ = [
    "LlmClient",
    "LlmConfigError",
    "LlmError",
    "LlmReply",
    "LlmRequestError",
    "LlmSettings",
    "LlmStage",
    "LlmUnavailable",
    "ModelSettings",
    "ReplyProgress",
    "StageOverrides",
    "StructuredOutputMode",
    "locate_answer",
    "parse_structured",
    "redact",
    "split_reasoning",
]
