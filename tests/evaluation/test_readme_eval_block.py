"""The README's "Evaluate on your map" commands, as written, in a fresh folder with the README's own
`office.yaml` (from "Your own map"), each run by bash with `t3` on PATH. The model the block points
`--llm-url` at is the scripted server over real HTTP playing a model distilled on the block's dataset
(tests/utils/distilled.py); its URL replaces the block's, the only change made."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from app.llm.testing import ScriptedLlmServer
from tests.utils.distilled import DistilledModel
from tests.utils.paths import REPO_ROOT

pytestmark = pytest.mark.slow  # a dataset build and three evaluations

README = (REPO_ROOT / "README.md").read_text()
SECTION = "### Evaluate on your map, and train a model for it"


def _section(title: str) -> str:
    start = README.index(f"{title}\n")
    following = re.search(r"^##+ ", README[start + len(title):], flags=re.MULTILINE)
    return README[start:start + len(title) + (following.start() if following else len(README))]


def _commands() -> list[str]:
    (block,) = re.findall(r"```bash\n(.*?)```", _section(SECTION), flags=re.DOTALL)
    return [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def test_the_readme_evaluation_commands_run_as_written(tmp_path):
    office = re.search(r"Write `office.yaml`:\n\n```yaml\n(.*?)```", README, flags=re.DOTALL).group(1)
    (tmp_path / "office.yaml").write_text(office)
    commands = _commands()
    url = re.search(r"--llm-url (\S+)", " ".join(commands)).group(1)
    folder = re.search(r"--out (\S+)", " ".join(commands)).group(1)
    env = {key: value for key, value in os.environ.items() if not key.startswith("T3_")}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    model = DistilledModel(tmp_path / folder)
    outputs = []
    with ScriptedLlmServer(responder=model) as server:
        for command in commands:
            done = subprocess.run(["bash", "-c", command.replace(url, server.base_url)], cwd=tmp_path, env=env,
                                  capture_output=True, text=True, timeout=600)
            assert done.returncode == 0, f"{command}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
            outputs.append(done.stdout + done.stderr)
    assert model.unmatched == [] and model.calls  # the model was asked the dataset's own prompts

    reports = {path.parent.name: json.loads(path.read_text()) for path in tmp_path.glob("data/eval/reports/*/report.json")}
    compared = [Path(part).parent.name for part in commands[-1].split()[2:]]
    assert set(compared) <= set(reports) and len(reports) == 3
    own_rows = reports["office-specs-office-solver"]
    assert own_rows["scenario_file"] == "office.yaml" and own_rows["overall"]["succeeded"] == 1
    baseline, distilled = (reports[name] for name in compared)
    assert baseline["dataset_split"] == distilled["dataset_split"] == "test"
    assert baseline["overall"]["success_rate"] == 1.0  # every test spec has a verified plan
    assert distilled["backend"] == "llm" and distilled["overall"]["success_rate"] == 1.0
    assert distilled["scenario_hash"] == baseline["scenario_hash"] == own_rows["scenario_hash"]
    assert "success rate" in outputs[-1] and "no row changed status" in outputs[-1]
