"""The process's settings, read once: the service's, the LLM endpoints' and the controller sandbox's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.controller import SandboxSettings
from app.core.config import Settings
from app.llm import LlmSettings


@dataclass(frozen=True)
class Configuration:
    """Everything a T3 process is configured with; built once per process by `load_configuration`.

    `service` holds the `T3_*` service settings, `llm` the `T3_LLM_*` endpoints per stage, `sandbox` the
    limits and isolation for LLM-written controllers (its bubblewrap mode from `T3_SANDBOX_BUBBLEWRAP`,
    warm or fresh processes from `T3_SANDBOX_WARM`).
    """

    service: Settings
    llm: LlmSettings
    sandbox: SandboxSettings

    @classmethod
    def of(cls, service: Settings, llm: LlmSettings) -> Configuration:
        """The configuration of these service and LLM settings; the sandbox follows the service's."""
        return cls(service, llm, SandboxSettings(bubblewrap=service.sandbox_bubblewrap, warm=service.sandbox_warm))

    def with_service(self, **changes: Any) -> Configuration:
        """The same configuration with some service settings changed (the LLM settings kept)."""
        return Configuration.of(self.service.model_copy(update=changes), self.llm)


def load_configuration(**service_overrides: Any) -> Configuration:
    """The configuration from the environment; `service_overrides` (None: not given) win over `T3_*`."""
    service = Settings(**{name: value for name, value in service_overrides.items() if value is not None})
    return Configuration.of(service, LlmSettings())
