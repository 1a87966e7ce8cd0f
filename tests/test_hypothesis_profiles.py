"""The Hypothesis profile is chosen with T3_HYPOTHESIS_PROFILE (tests/conftest.py): `ci` by default, each
property with its own count, in proportion under `dev` and `thorough`; an unknown name stops the run."""

import os
import subprocess
import sys

from hypothesis import settings

from tests.utils.paths import REPO_ROOT
from tests.utils.properties import CI_EXAMPLES, examples

PROPERTY = "tests/stl/test_properties.py::test_negation_flips_the_sign"  # examples(300)


def _pytest(*args: str, profile: str | None) -> subprocess.CompletedProcess:
    env = {key: value for key, value in os.environ.items() if key != "T3_HYPOTHESIS_PROFILE"}
    if profile is not None:
        env["T3_HYPOTHESIS_PROFILE"] = profile
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-p", "no:cacheprovider", *args],
        capture_output=True, text=True, timeout=120, cwd=REPO_ROOT, env=env,
    )


def test_a_property_runs_its_own_count_scaled_to_the_loaded_profile():
    loaded = settings().max_examples
    assert examples(CI_EXAMPLES).max_examples == loaded
    assert examples(150).max_examples == max(10, round(150 * loaded / CI_EXAMPLES))
    assert settings.get_profile("ci").deadline is None


def test_the_dev_profile_is_chosen_by_the_environment_and_runs_a_sixth():
    run = _pytest(PROPERTY, "--hypothesis-show-statistics", profile="dev")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "- 50 passing," in run.stdout


def test_an_unknown_profile_stops_the_run_naming_the_choices():
    run = _pytest(PROPERTY, profile="nightly")
    assert run.returncode != 0
    assert "T3_HYPOTHESIS_PROFILE='nightly' is not a Hypothesis profile of this suite: use ci, dev or thorough" in (
        run.stdout + run.stderr
    )
