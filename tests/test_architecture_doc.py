"""docs/architecture.md's layer picture is the import-linter layers contract, floor for floor, and every
package in it has its paragraph: the page cannot drift from what `lint-imports` checks."""

import re
import tomllib

from tests.utils.paths import REPO_ROOT

PAGE = (REPO_ROOT / "docs" / "architecture.md").read_text()


def _layers_contract() -> list[str]:
    config = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())
    (layers,) = [c for c in config["tool"]["importlinter"]["contracts"] if c["type"] == "layers"]
    return layers["layers"]


def _picture() -> list[str]:
    block = PAGE.split("```\n", 2)[1]
    return [re.split(r"\s{2,}", line.strip())[0] for line in block.splitlines() if line.strip()]


def test_the_picture_is_the_layers_contract():
    assert _picture() == _layers_contract()


def test_every_package_of_the_picture_has_its_paragraph():
    bold = re.findall(r"^\*\*(.+?)\*\*:", PAGE, flags=re.MULTILINE)  # a paragraph opens with its packages in bold
    described = {name for heading in bold for name in re.findall(r"`([\w.]+)`", heading)}
    packages = {name.strip() for floor in _layers_contract() for name in floor.split("|")}
    assert packages - described == set()
