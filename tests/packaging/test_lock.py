"""requirements.lock (what the Docker image installs) pins every dependency pyproject.toml declares, at a
version its lower bound admits, with hashes: a dependency added without re-locking fails here."""

import re
import tomllib

from tests.utils.paths import REPO_ROOT

LOCK = (REPO_ROOT / "requirements.lock").read_text()
PINS = {
    match["name"].lower().replace("_", "-"): match["version"]
    for match in re.finditer(r"^(?P<name>[A-Za-z0-9_.-]+)==(?P<version>[^\s;\\]+)", LOCK, flags=re.MULTILINE)
}


def _version(text: str) -> tuple[int, ...]:
    return tuple(int(part) for part in re.findall(r"\d+", text)[:3])


def test_every_declared_dependency_is_pinned_at_or_above_its_lower_bound():
    declared = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    for requirement in declared:
        match = re.match(r"(?P<name>[A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*>=\s*(?P<bound>[\d.]+)", requirement)
        assert match, f"{requirement!r} has no lower bound"
        name = match["name"].lower().replace("_", "-")
        assert name in PINS, f"{name} is declared in pyproject.toml but not pinned in requirements.lock"
        assert _version(PINS[name]) >= _version(match["bound"]), f"{name}=={PINS[name]} is below {match['bound']}"


def test_every_pin_carries_hashes():
    blocks = re.split(r"\n(?=[A-Za-z0-9_.-]+==)", LOCK.split("\n", 2)[2])
    assert blocks and all("--hash=sha256:" in block for block in blocks)
