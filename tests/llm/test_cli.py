"""`t3 llm show` and `t3 llm check` against the scripted server (one test as a real `t3` subprocess)."""

import json
import os
import subprocess
import sys

from typer.testing import CliRunner

from app.controller.sandbox import isolation_level
from tests.utils.paths import REPO_ROOT
from app.llm.testing import ENGINES, Engine, ScriptedLlmServer, ScriptedReply
from app.cli import cli

KEY = "sk-cli-SECRET-abcdefghijklmnop"


def _without_llm_env(env: dict[str, str] | None) -> dict[str, str | None]:
    unset: dict[str, str | None] = {key: None for key in os.environ if key.startswith("T3_LLM_")}
    return {**unset, **(env or {})}


def t3(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`t3 llm ...` in a fresh process, as a user runs it."""
    clean = {key: value for key, value in os.environ.items() if not key.startswith("T3_LLM_")}
    return subprocess.run(
        [sys.executable, "-m", "app", "llm", *args], cwd=REPO_ROOT, env={**clean, **(env or {})},
        capture_output=True, text=True, timeout=60,
    )


def t3_llm(*args: str, env: dict[str, str] | None = None):
    """The same command in-process (fast)."""
    return CliRunner().invoke(cli, ["llm", *args], env=_without_llm_env(env))


def test_llm_check_calls_each_distinct_endpoint_once():
    script = [ScriptedReply(content='{"ok": true}', reasoning="easy", completion_tokens=5)] * 2
    with ScriptedLlmServer(script) as server:
        result = t3_llm("check", "--json", env={
            "T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "small", "T3_LLM_CONTROLLER_MODEL": "coder",
            "T3_LLM_API_KEY": KEY,
        })
    assert result.exit_code == 0, result.output
    results = json.loads(result.stdout)
    assert [(r["stages"], r["model"], r["ok"], r["mode"]) for r in results] == [
        (["translation", "task", "time"], "small", True, "json_schema"),
        (["controller"], "coder", True, "json_schema"),
    ]
    assert results[0]["reasoning"] is True
    assert results[0]["prompt_tokens"] == Engine().prompt_tokens(server.requests[0])
    assert [body["model"] for body in server.requests] == ["small", "coder"]


def test_llm_check_reports_a_refused_key_without_showing_it():
    with ScriptedLlmServer([ScriptedReply(status=401, content=f"Incorrect API key provided: {KEY}")]) as server:
        result = t3("check", env={"T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "m", "T3_LLM_API_KEY": KEY})
    assert result.returncode == 1
    assert result.stdout.startswith("FAIL  translation, task, time, controller: m at ")
    assert "HTTP 401: Incorrect API key provided: [REDACTED]" in result.stdout
    assert result.stdout.count(server.base_url) == 1, "the endpoint is named twice"
    assert f"m at {server.base_url}  refused the request: HTTP 401" in result.stdout
    assert KEY not in result.stdout + result.stderr


def test_llm_show_hides_the_key_and_needs_an_endpoint():
    shown = t3_llm("show", "--stage", "task", env={"T3_LLM_BASE_URL": "http://gpu:8000/v1", "T3_LLM_MODEL": "m",
                                                  "T3_LLM_TASK_MODEL": "big", "T3_LLM_API_KEY": KEY})
    assert shown.exit_code == 0, shown.output
    assert json.loads(shown.stdout)["task"]["model"] == "big" and KEY not in shown.stdout
    unconfigured = t3_llm("show")
    assert unconfigured.exit_code == 2
    assert unconfigured.stderr == "error: no stage has an LLM endpoint: set T3_LLM_BASE_URL and T3_LLM_MODEL\n"


def test_llm_show_reports_the_isolation_of_generated_controllers():
    endpoint = {"T3_LLM_BASE_URL": "http://gpu:8000/v1", "T3_LLM_MODEL": "m"}
    unisolated = json.loads(t3_llm("show", env={**endpoint, "T3_SANDBOX_BUBBLEWRAP": "off"}).stdout)
    assert unisolated["controller"]["sandbox"]["isolation"] == "seccomp+rlimits"
    assert unisolated["controller"]["sandbox"]["bubblewrap"] == "off"
    assert "runs without bubblewrap" in unisolated["controller"]["sandbox"]["warning"]
    assert "sandbox" not in unisolated["task"]  # only the controller stage runs generated code
    required = json.loads(t3_llm("show", "--stage", "controller", env={**endpoint, "T3_SANDBOX_BUBBLEWRAP": "require"}).stdout)
    isolation, warning = isolation_level("require")  # what this host can give: bubblewrap, or a refusal
    assert required["controller"]["sandbox"] == {"isolation": isolation, "bubblewrap": "require", "warning": warning}
    assert "sandbox" not in json.loads(t3_llm("show", "--stage", "task", env=endpoint).stdout)["task"]


OK = ScriptedReply(content='{"ok": true}', completion_tokens=5)


def test_llm_check_probes_each_configuration_with_its_max_tokens_and_a_prompt_of_its_size():
    with ScriptedLlmServer([OK] * 3) as server:
        result = t3_llm("check", "--json", env={
            "T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "m", "T3_LLM_TIME_MAX_TOKENS": "2048",
            "T3_LLM_CONTROLLER_TEMPERATURE": "0.5",
        })
    assert result.exit_code == 0, result.output
    results = json.loads(result.stdout)
    assert [(r["stages"], r["probe_prompt_tokens"]) for r in results] == [
        (["translation", "task"], 9200), (["time"], 8400), (["controller"], 7400),
    ]
    assert [(body["max_tokens"], body["temperature"]) for body in server.requests] == [(8192, 0.2), (2048, 0.2), (8192, 0.5)]
    # The prompt is as long as the stage's largest (about three characters a token), and is our prompts' text.
    first = server.requests[0]["messages"]
    assert 9200 * 3 - 200 <= sum(len(m["content"]) for m in first) <= 9200 * 3 + 200
    assert "You are the task planner" in first[1]["content"]
    assert results[0]["parameters"] == {
        "temperature": 0.2, "top_p": 1.0, "max_tokens": 8192, "stream": True, "stream_options": {"include_usage": True},
        "response_format": "json_schema",
    }


def test_llm_check_reports_the_parameters_an_openai_reasoning_model_gets():
    with ScriptedLlmServer([OK], engine=ENGINES["openai-reasoning"]) as server:
        result = t3_llm("check", "--stage", "task", env={"T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "o4-mini"})
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == f"ok    task: o4-mini at {server.base_url}"
    assert lines[1].startswith(
        "      mode json_schema; sends max_completion_tokens = 8192, no temperature, no top_p, streamed; probe of 9200 "
        "prompt tokens: "
    )
    assert lines[2:] == [
        "      note: sent max_completion_tokens instead of max_tokens (the endpoint refuses max_tokens)",
        "      note: left out temperature (the endpoint refuses temperature = 0.2)",
        "      note: left out top_p (the endpoint refuses top_p = 1.0)",
    ]


def test_llm_check_says_when_deepseek_clamps_a_max_tokens_above_its_range():
    with ScriptedLlmServer([OK], engine=ENGINES["deepseek"]) as server:
        result = t3_llm("check", "--stage", "controller", "--json", env={
            "T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "deepseek-chat", "T3_LLM_CONTROLLER_MAX_TOKENS": "16384",
        })
    (checked,) = json.loads(result.stdout)
    assert checked["ok"] and checked["parameters"]["max_tokens"] == 8192
    assert checked["notes"] == [
        "max_tokens 16384 lowered to 8192, the most the endpoint takes (set T3_LLM_CONTROLLER_MAX_TOKENS to stop this)"
    ]


def test_llm_check_fails_when_the_endpoint_silently_truncated_the_prompt_as_ollama_does():
    with ScriptedLlmServer([OK], engine=ENGINES["ollama-4k"]) as server:
        result = t3_llm("check", "--stage", "task", env={"T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "qwen3:8b"})
    assert result.exit_code == 1
    assert result.stdout.startswith(
        f"FAIL  task: qwen3:8b at {server.base_url}  the endpoint counted 4096 prompt tokens for a prompt of about 9200: "
        "it kept only part of it, as Ollama does"
    )
    assert "OLLAMA_CONTEXT_LENGTH=16384" in result.stdout


def test_probe_sizes_cover_each_stages_largest_prompt_on_every_built_in_scenario():
    """The first prompt on each built-in scenario plus a full history fits in the probe (sizes drift with prompts)."""
    from app.cascade._prompts import task_messages, time_messages, translation_messages
    from app.contracts import AttemptRecorder, MemorySink, PlanContext
    from app.dialogue import HISTORY_TOKENS, estimate_tokens
    from app.controller.cases import list_case_libraries
    from app.controller.prompting import controller_messages
    from app.domain import Budgets, Pose, Waypoint
    from app.llm.cli import PROBE_PROMPT_TOKENS
    from app.scenarios import load_scenario

    def tokens(messages):
        return sum(estimate_tokens(message["content"]) for message in messages)

    largest = {stage: 0 for stage in PROBE_PROMPT_TOKENS}
    for name in ("household", "chip", "navigation"):
        scenario = load_scenario(name)
        first = scenario.regions[0].name
        stl = f"eventually[0,10](in({first}))"
        context = PlanContext(
            scenario=scenario, instruction="go there", stl=stl, spec=scenario.spec(stl), start=Pose(x=1, y=1, theta=0),
            budgets=Budgets(), sink=AttemptRecorder(MemorySink()),
        )
        points = [Waypoint(x=2, y=2), Waypoint(x=3, y=3)]
        for stage, messages in (("translation", translation_messages(context, [])), ("task", task_messages(context, [])),
                                ("time", time_messages(context, points, []))):
            largest[stage] = max(largest[stage], tokens(messages))
    largest["controller"] = max(tokens(controller_messages(library)) for library in list_case_libraries())
    for stage, size in largest.items():
        assert size + HISTORY_TOKENS <= PROBE_PROMPT_TOKENS[stage] <= size + HISTORY_TOKENS + 300, stage
