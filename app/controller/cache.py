"""Reuse of verified controllers: one per robot model, surviving restarts.

`ControllerCache` (in app.contracts) is the seam: `FileControllerCache` keeps one JSON file per model key
in a folder (the composition root's is `<T3_DATA_DIR>/controllers`); `app.storage.DatabaseControllerCache`
keeps them in the database.
The key hashes the robot's kinematics and limits together with the case library's content, so a
controller verified against an older library is not reused once the library changes.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

from pydantic import ValidationError

from app.contracts.controllers import CachedController
from app.controller.cases import CaseLibrary
from app.robot import RobotKinematics

_SIMULATOR_VERSION = "unicycle-euler-1"  # bump when the simulator's semantics change


def robot_model_key(robot: RobotKinematics, library: CaseLibrary) -> str:
    """A stable hash of the kinematics, the limits, the simulator version and the library's cases."""
    content = {
        "simulator": _SIMULATOR_VERSION,
        "robot": robot.model_dump(mode="json"),
        "cases": [case.model_dump(mode="json") for case in library.cases],
    }
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:24]
    return f"{robot.kind}-{digest}"


def default_cache_dir() -> Path:
    """`./data/controllers`: the folder of a cache given none. It reads no setting: a T3 process's cache
    comes from the composition root, which passes the configured data folder's."""
    return Path("data") / "controllers"


class FileControllerCache:
    """One `<key>.json` per robot model in `folder`; writes are atomic (temp file + rename)."""

    def __init__(self, folder: Path | str | None = None) -> None:
        self.folder = Path(folder) if folder is not None else default_cache_dir()

    def _path(self, key: str) -> Path:
        if not key.replace("-", "").isalnum():
            raise ValueError(f"invalid controller cache key {key!r}")
        return self.folder / f"{key}.json"

    def get(self, key: str) -> CachedController | None:
        path = self._path(key)
        try:
            entry = CachedController.model_validate_json(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, ValidationError, ValueError):
            return None  # an unreadable entry is a miss; the next verified controller replaces it
        return entry if entry.key == key else None

    def put(self, entry: CachedController) -> None:
        path = self._path(entry.key)
        self.folder.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(dir=self.folder, prefix=f".{entry.key}.", suffix=".tmp")
        try:
            with os.fdopen(descriptor, "w") as handle:
                handle.write(entry.model_dump_json(indent=2))
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
