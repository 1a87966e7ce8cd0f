"""`t3 llm show` and `t3 llm check` against the scripted server (one test as a real `t3` subprocess)."""

import json
import os
import subprocess
import sys

from typer.testing import CliRunner

from app.controller.sandbox import isolation_level
from tests.utils.paths import REPO_ROOT
from app.llm.testing import ScriptedLlmServer, ScriptedReply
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
    script = [ScriptedReply(content='{"ok": true}', reasoning="easy", prompt_tokens=20, completion_tokens=5)] * 2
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
    assert results[0]["reasoning"] is True and results[0]["prompt_tokens"] == 20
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
