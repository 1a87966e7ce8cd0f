"""Suite-wide fixtures and the Hypothesis profiles. Package-specific fixtures live beside their tests."""

import os

import pytest
from hypothesis import settings

# Shared helpers assert too (assert_problem, submit, ...): pytest explains their failures as it does a test's.
pytest.register_assert_rewrite("tests.utils")

from tests.utils.paths import SHARED_DIR  # after the rewrite hook, which must precede the import
from tests.utils.properties import CI_EXAMPLES

# Hypothesis profiles, chosen with T3_HYPOTHESIS_PROFILE (default `ci`, what the README's test line and
# .ci/run use). `ci`: the example counts the suite is trusted with, each property's own (`examples(n)`,
# tests/utils/properties.py), no deadline (a loaded 2-core machine is no reason to fail), and the failing
# example's reproduction blob printed. `dev`: a sixth of them, for a quick run while editing. `thorough`:
# ten times as many, after touching the STL engine or before a release.
settings.register_profile("ci", max_examples=CI_EXAMPLES, deadline=None, print_blob=True)
settings.register_profile("dev", settings.get_profile("ci"), max_examples=CI_EXAMPLES // 6)
settings.register_profile("thorough", settings.get_profile("ci"), max_examples=CI_EXAMPLES * 10)
HYPOTHESIS_PROFILE = os.environ.get("T3_HYPOTHESIS_PROFILE", "ci")
if HYPOTHESIS_PROFILE not in ("ci", "dev", "thorough"):
    raise pytest.UsageError(
        f"T3_HYPOTHESIS_PROFILE={HYPOTHESIS_PROFILE!r} is not a Hypothesis profile of this suite: use ci, dev or thorough"
    )
settings.load_profile(HYPOTHESIS_PROFILE)

DEV_SET = SHARED_DIR / "data" / "household_dev.jsonl"


@pytest.fixture(scope="session")
def household_dev_rows() -> list[dict]:
    """The T3 authors' 150 household dev rows, read from ../shared (never copied into the repo)."""
    import json

    if not DEV_SET.exists():
        pytest.skip(f"{DEV_SET} is absent: the authors' dev set lives in ../shared, which a user's clone has not")
    return [json.loads(line) for line in DEV_SET.read_text().splitlines() if line.strip()]
