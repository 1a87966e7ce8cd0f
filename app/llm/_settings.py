"""LLM settings: `ModelSettings` (the per-call value object) and `LlmSettings` (loaded from the environment).

One default endpoint for every stage (`T3_LLM_BASE_URL`, `T3_LLM_API_KEY`, `T3_LLM_MODEL`, ...) and per-stage
overrides `T3_LLM_<STAGE>_<FIELD>` (e.g. `T3_LLM_TASK_MODEL`, `T3_LLM_CONTROLLER_BASE_URL`).
"""

import difflib
from urllib.parse import urlsplit
from typing import Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.llm._errors import LlmConfigError

LlmStage = Literal["translation", "task", "time", "controller"]
StructuredOutputMode = Literal["json_schema", "json_object", "text"]
TokenLimitParameter = Literal["auto", "max_tokens", "max_completion_tokens"]
SamplingParameters = Literal["auto", "send", "omit"]
STAGES: tuple[str, ...] = get_args(LlmStage)
DEFAULT_MAX_CONNECTIONS = 512
# Reasoning models count their thinking against max_tokens: a task plan or a controller can take several
# thousand tokens of thought before the answer. 8192 is the most DeepSeek's API takes (it refuses more), and
# leaves room for the prompt in a 16k context. Used where neither T3_LLM_MAX_TOKENS nor the stage's own
# T3_LLM_<STAGE>_MAX_TOKENS is set.
STAGE_MAX_TOKENS: dict[str, int] = {"translation": 8192, "task": 8192, "time": 8192, "controller": 8192}

_PLACEHOLDER_KEYS = {
    "changeme", "change-me", "change_me", "sk-...", "sk-xxx", "sk-xxxx", "xxx", "todo", "replaceme",
    "replace-me", "your-api-key", "your_api_key", "your-key-here", "<api-key>", "<your-api-key>", "...",
}


def _refuse_placeholder(key: SecretStr | None) -> SecretStr | None:
    if key is None:
        return None
    value = key.get_secret_value().strip()
    if not value:
        return None
    if value.lower() in _PLACEHOLDER_KEYS or (value.startswith("<") and value.endswith(">")):
        raise ValueError(
            f"the API key is the placeholder {value!r}: set T3_LLM_API_KEY to a real key, or leave it unset "
            "for endpoints that need none (Ollama, vLLM, llama.cpp)"
        )
    return SecretStr(value)


def _normalise_base_url(url: str | None) -> str | None:
    if url is None or not url.strip():
        return None
    url = url.strip().rstrip("/")
    if not url.startswith(("http://", "https://")):
        raise ValueError(f"the base URL {url!r} must start with http:// or https:// (e.g. http://127.0.0.1:11434/v1)")
    try:
        parts = urlsplit(url)
        parts.port  # raises ValueError when out of range
    except ValueError as exc:
        raise ValueError(f"the base URL {url!r} is malformed: {exc}") from None
    if not parts.hostname:
        raise ValueError(f"the base URL {url!r} has no host")
    return url


class CallKnobs(BaseModel):
    """Sampling, timeout and retry knobs shared by `ModelSettings` and the `LlmSettings` defaults."""

    temperature: float = Field(0.2, ge=0.0, le=2.0)
    top_p: float = Field(1.0, gt=0.0, le=1.0)
    max_tokens: int = Field(4096, ge=1)
    timeout_s: float = Field(120.0, gt=0)
    idle_timeout_s: float = Field(60.0, gt=0)
    stream: bool = True
    token_limit_parameter: TokenLimitParameter = "auto"
    sampling_parameters: SamplingParameters = "auto"
    max_retries: int = Field(3, ge=0, le=20)
    backoff_s: float = Field(0.5, ge=0)
    backoff_max_s: float = Field(20.0, ge=0)
    retry_after_max_s: float = Field(60.0, ge=0)
    structured_output: StructuredOutputMode = "json_schema"


class ModelSettings(CallKnobs):
    """Everything one chat-completion call needs: endpoint, model and sampling, timeouts and retries.

    `temperature` and `top_p` are sent (Ollama's OpenAI endpoint defaults both to 1.0 otherwise) unless
    the endpoint refuses them (OpenAI's reasoning models) and `sampling_parameters` is `auto`; `omit`
    never sends them, `send` always does. `max_tokens` goes as `max_tokens` until the endpoint asks for
    `max_completion_tokens` (`token_limit_parameter` `auto`), or as the one `token_limit_parameter` names.
    `structured_output` is the strongest mode to try first; the client falls back from it when the
    endpoint refuses the format.

    Replies stream (`stream`): `timeout_s` bounds the wait for the reply to begin (its first chunk, or
    the whole reply from an endpoint that does not stream), `idle_timeout_s` each wait between chunks,
    so a long generation at a steady pace is never cut by a total timeout. Backoff before retry n
    (0-based) is `backoff_s * 2**n` (jittered, at most `backoff_max_s`); a Retry-After header is
    honoured up to `retry_after_max_s`. `stage` names the stage these settings are for, so an error can
    name the stage's own variable (`T3_LLM_TASK_MAX_TOKENS`).
    """

    model_config = ConfigDict(frozen=True, extra="forbid", hide_input_in_errors=True)

    base_url: str
    model: str = Field(min_length=1)
    api_key: SecretStr | None = None
    stage: LlmStage | None = None

    _check_key = field_validator("api_key")(_refuse_placeholder)

    def variable(self, field: str) -> str:
        """The environment variable that sets `field` for these settings' stage (`T3_LLM_TASK_MAX_TOKENS`)."""
        stage = f"{self.stage.upper()}_" if self.stage else ""
        return f"T3_LLM_{stage}{field.upper()}"

    @field_validator("base_url")
    @classmethod
    def _check_base_url(cls, url: str) -> str:
        normalised = _normalise_base_url(url)
        if normalised is None:
            raise ValueError("the base URL is empty")
        return normalised

    @property
    def chat_completions_url(self) -> str:
        return f"{self.base_url}/chat/completions"


class StageOverrides(BaseModel):
    """Fields one stage sets differently from the default (unset fields inherit)."""

    model_config = ConfigDict(extra="forbid", hide_input_in_errors=True)

    base_url: str | None = None
    api_key: SecretStr | None = None
    model: str | None = None
    temperature: float | None = None
    top_p: float | None = None
    max_tokens: int | None = None
    timeout_s: float | None = None
    idle_timeout_s: float | None = None
    stream: bool | None = None
    token_limit_parameter: TokenLimitParameter | None = None
    sampling_parameters: SamplingParameters | None = None
    max_retries: int | None = None
    structured_output: StructuredOutputMode | None = None

    _check_key = field_validator("api_key")(_refuse_placeholder)
    _check_url = field_validator("base_url")(_normalise_base_url)


class LlmSettings(CallKnobs, BaseSettings):
    """The LLM configuration of the whole service, read from `T3_LLM_*` environment variables.

    Construct it where the process starts and pass it (or the `ModelSettings` it yields) in; tests pass
    keyword arguments instead of touching the environment.
    """

    model_config = SettingsConfigDict(
        env_prefix="T3_LLM_",
        env_nested_delimiter="_",
        env_nested_max_split=1,
        extra="ignore",
        hide_input_in_errors=True,
    )

    base_url: str | None = None
    api_key: SecretStr | None = None
    model: str | None = None
    # Per process, all endpoints together: requests beyond it wait for a free connection.
    max_connections: int = Field(DEFAULT_MAX_CONNECTIONS, ge=1, le=65536)

    translation: StageOverrides = Field(default_factory=StageOverrides)
    task: StageOverrides = Field(default_factory=StageOverrides)
    time: StageOverrides = Field(default_factory=StageOverrides)
    controller: StageOverrides = Field(default_factory=StageOverrides)

    _check_key = field_validator("api_key")(_refuse_placeholder)
    _check_url = field_validator("base_url")(_normalise_base_url)

    def _resolved(self, stage: str) -> dict:
        if stage not in STAGES:
            close = difflib.get_close_matches(stage, STAGES, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise LlmConfigError(f"unknown LLM stage {stage!r}{hint}; the stages are {', '.join(STAGES)}")
        overrides = getattr(self, stage).model_dump(exclude_none=True)
        defaults = self.model_dump(include=set(ModelSettings.model_fields) & set(type(self).model_fields))
        if "max_tokens" not in self.model_fields_set:
            defaults["max_tokens"] = STAGE_MAX_TOKENS[stage]
        return {**{k: v for k, v in defaults.items() if v is not None}, **overrides}

    def stage_configured(self, stage: str, model_override: str | None = None) -> bool:
        """Whether the stage has an endpoint and a model (`model_override`, a plan request's, counts)."""
        fields = self._resolved(stage)
        return bool(fields.get("base_url") and (model_override or fields.get("model")))

    @property
    def configured(self) -> bool:
        """True when the default endpoint (base URL and model) is set."""
        return bool(self.base_url and self.model)

    def for_stage(self, stage: str, model_override: str | None = None) -> ModelSettings:
        """The settings one stage calls with; `model_override` is a plan request's choice of model. A name
        that is not an LlmStage raises LlmConfigError naming the stages (stage names come from users)."""
        fields = {**self._resolved(stage), "stage": stage}
        if model_override:
            fields["model"] = model_override
        missing = [name for name in ("base_url", "model") if not fields.get(name)]
        if missing:
            variables = " and ".join(f"T3_LLM_{name.upper()}" for name in missing)
            per_stage = " and ".join(f"T3_LLM_{stage.upper()}_{name.upper()}" for name in missing)
            raise LlmConfigError(
                f"no LLM endpoint for the {stage} stage: set {variables} (or {per_stage}), "
                "or choose a backend that needs no LLM"
            )
        try:
            return ModelSettings(**fields)
        except ValidationError as exc:
            problems = "; ".join(
                f"{'.'.join(str(part) for part in error['loc'])}: {error['msg']}" for error in exc.errors()
            )
            raise LlmConfigError(f"the {stage} stage's LLM settings are invalid: {problems}") from None
