"""Typed dependencies: settings, database units of work, the calling API key, scenarios."""

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from app.api.catalog import ScenarioCatalog
from app.api.problems import Problem
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.storage.db import Database
from app.storage.plans import any_active_api_key, find_api_key


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_database(request: Request) -> Database:
    return request.app.state.database


def get_scenarios(request: Request) -> ScenarioCatalog:
    return request.app.state.scenarios


def get_backend_rule(request: Request) -> Callable[[PlanRequest], Backend]:
    return request.app.state.choose_backend


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
ScenariosDep = Annotated[ScenarioCatalog, Depends(get_scenarios)]
BackendRuleDep = Annotated[Callable[[PlanRequest], Backend], Depends(get_backend_rule)]


def get_read_session(database: DatabaseDep) -> Iterator[Session]:
    with database.read() as session:
        yield session


SessionDep = Annotated[Session, Depends(get_read_session)]
"""A read-only unit of work. Routes that write open `database.write()` themselves: one commit each."""

_bearer = HTTPBearer(auto_error=False, description="an API key made by `t3 api-key create`")
_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="the same key, in a header")


@dataclass(frozen=True)
class Caller:
    """Who is asking: an API key's id, or None for anonymous use (allowed while no key exists)."""

    key_id: str | None
    key_name: str | None = None


def get_caller(
    database: DatabaseDep,
    settings: SettingsDep,
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    header_key: Annotated[str | None, Depends(_api_key_header)],
) -> Caller:
    presented = header_key or (bearer.credentials if bearer is not None else None)
    with database.read() as session:
        if presented is None:
            if settings.require_api_keys or any_active_api_key(session):
                raise Problem(
                    401,
                    "api-key-required",
                    "This service requires an API key: send `Authorization: Bearer <key>` or `X-API-Key: <key>` "
                    "(an operator makes one with `t3 api-key create --name NAME`).",
                    headers={"WWW-Authenticate": "Bearer"},
                )
            return Caller(key_id=None)
        # A NUL byte cannot be in a key we issued (and PostgreSQL would refuse the lookup).
        record = find_api_key(session, presented) if "\x00" not in presented else None
    if record is None:
        # Never echo the presented key: it may be a real secret meant for another service.
        raise Problem(
            401,
            "invalid-api-key",
            "The API key is not valid: it is unknown or revoked.",
            headers={"WWW-Authenticate": 'Bearer error="invalid_token"'},
        )
    return Caller(key_id=record.id, key_name=record.name)


ApiKeyDep = Annotated[Caller, Depends(get_caller)]
