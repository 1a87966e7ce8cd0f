"""`t3 plan` as a user runs it: a real subprocess, against the scripted LLM server when one is needed."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from typer.testing import CliRunner

from app.cli import cli
from tests.utils.paths import REPO_ROOT
from app.llm.testing import ScriptedLlmServer
from tests.utils.stage_scripts import StageScript, times_reply, waypoints_reply

SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen))"


def t3(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    clean = {key: value for key, value in os.environ.items() if not key.startswith("T3_LLM_")}
    return subprocess.run(
        [sys.executable, "-m", "app", *args], cwd=REPO_ROOT, env={**clean, **(env or {})},
        capture_output=True, text=True, timeout=60,
    )


def test_plan_llm_backend_without_llm_configured_says_what_to_set():
    result = t3("plan", "--scenario", "household", "--stl", SPEC, "--backend", "llm")
    assert result.returncode == 2
    assert "T3_LLM_BASE_URL" in result.stderr and "T3_LLM_MODEL" in result.stderr


def test_plan_needs_a_formula_or_an_instruction():
    result = CliRunner().invoke(cli, ["plan", "--scenario", "household"])
    assert result.exit_code == 2
    assert "give --stl FORMULA or --instruction TEXT" in result.stderr


def test_plan_unknown_scenario_lists_the_known_ones():
    result = CliRunner().invoke(cli, ["plan", "--scenario", "castle", "--stl", SPEC])
    assert result.exit_code == 2
    assert "unknown scenario 'castle'" in result.stderr and "household" in result.stderr


def test_plan_bad_logical_mode_is_refused():
    result = CliRunner().invoke(cli, ["plan", "--scenario", "household", "--stl", SPEC, "--logical-mode", "loose"])
    assert result.exit_code == 2
    assert "--logical-mode must be relaxed or untimed, not 'loose'" in result.stderr


def test_plan_json_prints_the_plan_resource_with_every_attempt(tmp_path):
    from app.robot import reference_code

    script = StageScript(
        task=[waypoints_reply((3.5, 4.5)), waypoints_reply((3.5, 4.5), (0.5, 1.0))],
        time=[times_reply(3.0, 7.0)],
        controller=[f"```python\n{reference_code()}\n```"],
    )
    with ScriptedLlmServer(responder=script) as server:
        result = t3("plan", "--scenario", "household", "--stl", SPEC, "--backend", "llm", "--json", env={
            "T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "scripted", "T3_DATA_DIR": str(tmp_path),
        })
    assert result.returncode == 0, result.stderr
    plan = json.loads(result.stdout)
    assert plan["status"] == "succeeded" and plan["rho"] >= 0 and plan["stage"] == "trajectory"
    assert plan["backend"] == "llm" and plan["model"] is None and plan["id"] is None and plan["links"] is None
    history = plan["data"]
    assert [a["stage"] for a in history] == ["task", "task", "time", "controller", "trajectory"]
    assert history[0]["verdict"] == "fail" and "Kitchen" in history[0]["explanation"]
    assert [a["index"] for a in history] == [a["seq"] for a in history] == list(range(plan["attempts"]))
    assert plan["best_attempt"] == 4 and history[4]["rho"] == plan["rho"]
    assert plan["llm_calls"] == sum(len(a["calls"]) for a in history)
    assert plan["trajectory"] and plan["stl"] == SPEC
    assert plan["started_at"] <= history[0]["created_at"] <= plan["finished_at"]


def test_plan_failure_names_the_best_attempt(tmp_path):
    script = StageScript(task=[waypoints_reply((3.5, 4.5))] * 2)
    with ScriptedLlmServer(responder=script) as server:
        result = t3(
            "plan", "--scenario", "household", "--stl", SPEC, "--backend", "llm", "--json", env={
                "T3_LLM_BASE_URL": server.base_url, "T3_LLM_MODEL": "scripted", "T3_DATA_DIR": str(tmp_path),
            },
        )
    assert result.returncode == 1, result.stderr
    plan = json.loads(result.stdout)
    assert plan["status"] == "failed" and plan["trajectory"] is None
    best = plan["data"][plan["best_attempt"]]
    assert best["rho"] == plan["rho"] == max(a["rho"] for a in plan["data"])
    assert f"#{plan['best_attempt']}" in plan["reason"]
