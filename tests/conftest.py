"""Suite-wide fixtures. Package-specific fixtures live beside their tests."""

import pytest

# Shared helpers assert too (assert_problem, submit, ...): pytest explains their failures as it does a test's.
pytest.register_assert_rewrite("tests.utils")

from tests.utils.paths import SHARED_DIR  # after the rewrite hook, which must precede the import

DEV_SET = SHARED_DIR / "data" / "household_dev.jsonl"


@pytest.fixture(scope="session")
def household_dev_rows() -> list[dict]:
    """The T3 authors' 150 household dev rows, read from ../shared (never copied into the repo)."""
    import json

    if not DEV_SET.exists():
        pytest.skip(f"{DEV_SET} is absent: the authors' dev set lives in ../shared, which a user's clone has not")
    return [json.loads(line) for line in DEV_SET.read_text().splitlines() if line.strip()]
