"""What importing a lower package loads: the stages and the LLM seam pull in no orchestrator and no web server.

import-linter checks our own packages' layers; it cannot see third-party ones, so a stage that
imported the API (or a seam that re-exported the scripted server) would pass it and still load
uvicorn and starlette in every process that plans.
"""

import json
import subprocess
import sys

import pytest

HEAVY = ("app.cascade", "app.api", "app.composition", "uvicorn", "starlette", "fastapi")


def _modules_loaded_by(module: str) -> list[str]:
    code = f"import json, sys, {module}; print(json.dumps(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    return json.loads(result.stdout)


@pytest.mark.parametrize(
    "module", ["app.controller", "app.solver", "app.llm", "app.verification", "app.contracts", "app.admission", "app.dialogue"]
)
def test_a_lower_package_loads_no_orchestrator_and_no_web_server(module):
    loaded = _modules_loaded_by(module)
    assert [m for m in loaded if any(m == heavy or m.startswith(heavy + ".") for heavy in HEAVY)] == []


def test_the_scripted_server_is_loaded_only_when_asked_for():
    assert "app.llm.testing" not in _modules_loaded_by("app.llm")
    assert "uvicorn" in _modules_loaded_by("app.llm.testing")
