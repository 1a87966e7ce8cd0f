"""`t3 scenarios validate FILE`: the API's checks and words on a file, exit 2 when it is refused."""

import json
import re
import os
import subprocess
import sys

from app.core.config import Settings
from app.scenarios import ScenarioInvalid, ScenarioLimits, read_document
from tests.utils.paths import REPO_ROOT
from tests.utils.user_maps import OFFICE, REFUSALS, as_yaml


def _t3(*args, env=None):
    clean = {key: value for key, value in os.environ.items() if not key.startswith("T3_")}
    return subprocess.run([sys.executable, "-m", "app", "scenarios", *args], capture_output=True, text=True,
                          timeout=60, cwd=REPO_ROOT, env={**clean, **(env or {})})


def test_a_valid_file_passes_in_yaml_and_json(tmp_path):
    (tmp_path / "office.yaml").write_bytes(as_yaml(OFFICE))
    (tmp_path / "office.json").write_text(json.dumps(OFFICE))
    done = _t3("validate", str(tmp_path / "office.yaml"))
    assert done.returncode == 0, done.stderr
    assert "scenario 'office' is valid: 7 regions, 3 rules; content hash " in done.stdout
    canonical = json.loads(_t3("validate", str(tmp_path / "office.json"), "--json").stdout)
    assert canonical["regions"][0]["polygon"]["vertices"][0] == [0.5, 0.5]


def test_a_refused_file_exits_2_with_the_words_of_the_api(tmp_path):
    _, document, _, path, _, _ = next(case for case in REFUSALS if case[2] == "polygon-not-simple")
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(as_yaml(document))
    done = _t3("validate", str(bad))
    assert done.returncode == 2 and done.stdout == ""
    try:
        read_document(as_yaml(document), media="yaml", limits=ScenarioLimits.from_settings(Settings()))
    except ScenarioInvalid as invalid:
        expected = f"error: {bad}: {invalid}"
    assert done.stderr.strip() == expected
    assert expected.endswith(f"{path}: the polygon is not simple (Self-intersection[9 6.25])")


def test_the_operator_caps_are_read_from_the_environment_and_named(tmp_path):
    (tmp_path / "office.yaml").write_bytes(as_yaml(OFFICE))
    done = _t3("validate", str(tmp_path / "office.yaml"), env={"T3_MAX_POLYGON_VERTICES": "4"})
    assert done.returncode == 2
    assert "regions[0].polygon: 5 vertices, more than this service accepts (4, set by the operator as " \
           "T3_MAX_POLYGON_VERTICES)" in done.stderr
    missing = _t3("validate", str(tmp_path / "nowhere.yaml"))
    assert missing.returncode == 2 and "cannot read the file (No such file or directory)" in missing.stderr


def test_the_readme_map_passes_and_its_plans_name_its_regions():
    readme = (REPO_ROOT / "README.md").read_text()
    section = readme[readme.index("### Your own map"):readme.index("### Point it at an LLM")]
    text = section.split("```yaml\n", 1)[1].split("```", 1)[0]
    scenario = read_document(text.encode(), media="yaml", limits=ScenarioLimits.from_settings(Settings()),
                             reserved=("chip", "household", "navigation"))
    assert any(region.polygon is not None for region in scenario.regions)
    for formula in re.findall(r"eventually\[0,30\]\(in\(\w+\)\)", section):
        scenario.parse(formula)
