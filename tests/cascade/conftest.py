"""Fixtures for the cascade: the household scenario, an LLM client and the real trajectory stage (the
scripted model and the trajectory stand-in are in tests/utils/stage_scripts.py)."""

from __future__ import annotations

import pytest

from app.llm import LlmClient
from app.scenarios import load_scenario


@pytest.fixture(scope="session")
def household():
    return load_scenario("household")


@pytest.fixture
async def llm_client():
    async with LlmClient() as client:
        yield client


@pytest.fixture
def anyio_backend() -> str:
    return "asyncio"


@pytest.fixture(scope="session")
def controller_stage(tmp_path_factory):
    """app.controller's real trajectory stage: the verified reference controller, simulated in its sandbox
    (the scripts here answer no controller stage)."""
    from app.controller import ControllerStage, FileControllerCache
    from tests.utils.stage_scripts import ReferenceControllerStage

    return ReferenceControllerStage(ControllerStage(FileControllerCache(tmp_path_factory.mktemp("controllers"))))
