"""Fixtures for the scenario tests: a scratch scenarios folder holding a valid scenario to break."""

from pathlib import Path

import pytest
import yaml


@pytest.fixture
def scenario_folder(tmp_path: Path):
    """`write(data, name="lab")` writes `<tmp>/<name>.yaml` and returns its path; the folder is `write.folder`."""

    def write(data: dict | str, name: str = "lab") -> Path:
        path = tmp_path / f"{name}.yaml"
        path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
        return path

    write.folder = tmp_path
    return write
