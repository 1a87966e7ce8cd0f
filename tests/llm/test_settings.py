"""LlmSettings from the environment, per-stage overrides, placeholder keys."""

import re

import pytest
from pydantic import ValidationError

from app.llm import LlmConfigError, LlmSettings, ModelSettings


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    import os

    for name in [name for name in os.environ if name.startswith("T3_LLM_")]:
        monkeypatch.delenv(name)
    return monkeypatch


def test_settings_from_environment_with_stage_overrides(clean_env):
    clean_env.setenv("T3_LLM_BASE_URL", "http://127.0.0.1:11434/v1/")
    clean_env.setenv("T3_LLM_API_KEY", "real-key-0123456789")
    clean_env.setenv("T3_LLM_MODEL", "qwen3:8b")
    clean_env.setenv("T3_LLM_TEMPERATURE", "0.4")
    clean_env.setenv("T3_LLM_MAX_TOKENS", "2048")
    clean_env.setenv("T3_LLM_TIMEOUT_S", "30")
    clean_env.setenv("T3_LLM_TASK_MODEL", "deepseek-chat")
    clean_env.setenv("T3_LLM_TASK_BASE_URL", "https://api.deepseek.com/v1")
    clean_env.setenv("T3_LLM_TIME_MAX_TOKENS", "512")
    clean_env.setenv("T3_LLM_CONTROLLER_STRUCTURED_OUTPUT", "json_object")

    settings = LlmSettings()

    assert settings.configured
    translation = settings.for_stage("translation")
    assert (translation.base_url, translation.model, translation.temperature) == (
        "http://127.0.0.1:11434/v1", "qwen3:8b", 0.4
    )
    assert (translation.max_tokens, translation.timeout_s) == (2048, 30.0)
    assert translation.api_key.get_secret_value() == "real-key-0123456789"
    task = settings.for_stage("task")
    assert (task.base_url, task.model, task.temperature) == ("https://api.deepseek.com/v1", "deepseek-chat", 0.4)
    assert settings.for_stage("time").max_tokens == 512
    assert settings.for_stage("controller").structured_output == "json_object"
    assert settings.for_stage("controller").chat_completions_url == "http://127.0.0.1:11434/v1/chat/completions"


def test_settings_retry_knobs_reach_every_stage(clean_env):
    clean_env.setenv("T3_LLM_MAX_RETRIES", "5")
    clean_env.setenv("T3_LLM_BACKOFF_MAX_S", "2.5")
    clean_env.setenv("T3_LLM_RETRY_AFTER_MAX_S", "9")
    clean_env.setenv("T3_LLM_TIME_MAX_RETRIES", "1")
    settings = LlmSettings(base_url="http://localhost:8000/v1", model="m", backoff_s=0.01)
    task, time = settings.for_stage("task"), settings.for_stage("time")
    assert (task.max_retries, task.backoff_s, task.backoff_max_s, task.retry_after_max_s) == (5, 0.01, 2.5, 9.0)
    assert time.max_retries == 1


def test_for_stage_model_override_wins_over_stage_model(clean_env):
    settings = LlmSettings(base_url="http://localhost:8000/v1", model="a", task={"model": "b"})
    assert settings.for_stage("task").model == "b"
    assert settings.for_stage("task", model_override="c").model == "c"
    assert settings.for_stage("time", model_override="c").model == "c"


def test_for_stage_unconfigured_names_the_variables(clean_env):
    settings = LlmSettings(model="qwen3:8b")
    assert not settings.configured
    with pytest.raises(LlmConfigError) as caught:
        settings.for_stage("task")
    assert str(caught.value) == (
        "no LLM endpoint for the task stage: set T3_LLM_BASE_URL (or T3_LLM_TASK_BASE_URL), "
        "or choose a backend that needs no LLM"
    )


def test_for_stage_invalid_override_names_the_stage_and_field(clean_env):
    clean_env.setenv("T3_LLM_TIME_TEMPERATURE", "7")
    settings = LlmSettings(base_url="http://x/v1", model="m")
    assert settings.for_stage("task").temperature == 0.2
    with pytest.raises(LlmConfigError) as caught:
        settings.for_stage("time")
    assert str(caught.value) == (
        "the time stage's LLM settings are invalid: temperature: Input should be less than or equal to 2"
    )


def test_stage_configured_by_its_own_overrides_only(clean_env):
    settings = LlmSettings(controller={"base_url": "http://gpu:8000/v1", "model": "coder"})
    assert not settings.configured
    assert settings.stage_configured("controller") and not settings.stage_configured("task")


def test_for_stage_unknown_stage_lists_the_stages(clean_env):
    with pytest.raises(LlmConfigError) as caught:
        LlmSettings(base_url="http://x/v1", model="m").for_stage("tasks")
    assert str(caught.value) == (
        "unknown LLM stage 'tasks' (did you mean 'task'?); the stages are translation, task, time, controller"
    )


@pytest.mark.parametrize("placeholder", ["changeme", "sk-...", "CHANGEME", "<your-api-key>", "your-api-key"])
def test_settings_refuse_placeholder_keys(clean_env, placeholder):
    clean_env.setenv("T3_LLM_API_KEY", placeholder)
    with pytest.raises(ValidationError, match="the API key is the placeholder"):
        LlmSettings()
    with pytest.raises(ValidationError, match="the API key is the placeholder"):
        ModelSettings(base_url="http://x/v1", model="m", api_key=placeholder)
    with pytest.raises(ValidationError, match="the API key is the placeholder"):
        LlmSettings(task={"api_key": placeholder})


def test_settings_empty_key_means_no_key(clean_env):
    clean_env.setenv("T3_LLM_API_KEY", "")
    assert LlmSettings().api_key is None


@pytest.mark.parametrize(
    ("url", "problem"),
    [
        ("localhost:11434/v1", "the base URL 'localhost:11434/v1' must start with http:// or https://"),
        ("http://127.0.0.1:99999/v1", "the base URL 'http://127.0.0.1:99999/v1' is malformed: Port out of range"),
        ("http:///v1", "the base URL 'http:///v1' has no host"),
    ],
)
def test_settings_refuse_unusable_base_urls(clean_env, url, problem):
    with pytest.raises(ValidationError, match=re.escape(problem)):
        ModelSettings(base_url=url, model="m")
    with pytest.raises(ValidationError, match=re.escape(problem)):
        LlmSettings(task={"base_url": url})


def test_settings_never_show_the_key(clean_env):
    key = "sk-live-abcdefghijklmnop"
    settings = LlmSettings(base_url="http://x/v1", model="m", api_key=key)
    stage = settings.for_stage("task")
    for text in (repr(settings), str(settings), repr(stage), stage.model_dump_json(), settings.model_dump_json()):
        assert key not in text
    with pytest.raises(ValidationError) as caught:
        ModelSettings(base_url="http://x/v1", model="m", api_key=key, temperature=9)
    assert key not in str(caught.value)


def test_stage_max_tokens_defaults_fit_deepseeks_limit_unless_set(clean_env):
    settings = LlmSettings(base_url="http://localhost:8000/v1", model="m", controller={"max_tokens": 3000})
    assert {stage: settings.for_stage(stage).max_tokens for stage in ("translation", "task", "time", "controller")} == {
        "translation": 8192, "task": 8192, "time": 8192, "controller": 3000,
    }
    assert LlmSettings(base_url="http://localhost:8000/v1", model="m", max_tokens=1024).for_stage("task").max_tokens == 1024


def test_streaming_and_parameter_settings_reach_each_stage_and_name_their_variables(clean_env):
    clean_env.setenv("T3_LLM_IDLE_TIMEOUT_S", "30")
    clean_env.setenv("T3_LLM_TASK_IDLE_TIMEOUT_S", "90")
    clean_env.setenv("T3_LLM_STREAM", "false")
    clean_env.setenv("T3_LLM_TOKEN_LIMIT_PARAMETER", "max_completion_tokens")
    clean_env.setenv("T3_LLM_CONTROLLER_SAMPLING_PARAMETERS", "omit")
    settings = LlmSettings(base_url="http://localhost:8000/v1", model="m")
    task, controller = settings.for_stage("task"), settings.for_stage("controller")
    assert (task.idle_timeout_s, task.stream, task.token_limit_parameter, task.sampling_parameters) == (
        90.0, False, "max_completion_tokens", "auto"
    )
    assert (controller.idle_timeout_s, controller.sampling_parameters) == (30.0, "omit")
    assert task.variable("max_tokens") == "T3_LLM_TASK_MAX_TOKENS"
    assert ModelSettings(base_url="http://x/v1", model="m").variable("max_tokens") == "T3_LLM_MAX_TOKENS"
    clean_env.setenv("T3_LLM_SAMPLING_PARAMETERS", "sometimes")
    with pytest.raises(ValidationError, match="sampling_parameters"):
        LlmSettings()
