"""Fixtures for the solver tests: the three scenarios (the independent check is tests/utils/solver_checks.py)."""

import pytest

from app.scenarios import load_scenario


@pytest.fixture(scope="session")
def household():
    return load_scenario("household")


@pytest.fixture(scope="session")
def chip():
    return load_scenario("chip")


@pytest.fixture(scope="session")
def navigation():
    return load_scenario("navigation")
