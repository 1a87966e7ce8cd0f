"""The checkout's folders, for tests that read the repository itself or the reference data beside it."""

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
SHARED_DIR = REPO_ROOT.parent / "shared"
