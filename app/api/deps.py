"""Typed dependencies: settings, the database, the calling API key, a read route's `Reader`, scenarios."""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, TypeVar

from fastapi import Depends, Request
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.api.catalog import ScenarioCatalog
from app.api.problems import Problem
from app.core.config import Settings
from app.domain import Backend, PlanRequest
from app.storage.db import Database
from app.storage.plans import any_active_api_key, find_api_key


# Every dependency here is `async def`: FastAPI runs a plain `def` dependency in the thread pool, a hop
# that costs more than the dependency itself. Database work happens in the route, in one hop.


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_database(request: Request) -> Database:
    return request.app.state.database


async def get_scenarios(request: Request) -> ScenarioCatalog:
    return request.app.state.scenarios


async def get_backend_rule(request: Request) -> Callable[[PlanRequest], Backend]:
    return request.app.state.choose_backend


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
ScenariosDep = Annotated[ScenarioCatalog, Depends(get_scenarios)]
BackendRuleDep = Annotated[Callable[[PlanRequest], Backend], Depends(get_backend_rule)]

_bearer = HTTPBearer(auto_error=False, description="an API key made by `t3 api-key create`")
_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="the same key, in a header")


@dataclass(frozen=True)
class Caller:
    """Who is asking: an API key's id, or None for anonymous use (allowed while no key exists)."""

    key_id: str | None
    key_name: str | None = None


async def get_presented_key(
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    header_key: Annotated[str | None, Depends(_api_key_header)],
) -> str | None:
    """The key the request presents (not yet checked): `X-API-Key`, else the bearer token."""
    return header_key or (bearer.credentials if bearer is not None else None)


PresentedKeyDep = Annotated[str | None, Depends(get_presented_key)]


def resolve_caller(session: Session, settings: Settings, presented: str | None) -> Caller:
    """The caller `presented` names, looked up in the caller's session; a 401 `Problem` when it names none."""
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


async def get_caller(database: DatabaseDep, settings: SettingsDep, presented: PresentedKeyDep) -> Caller:
    """The caller, resolved in a read session of its own (routes that write: they open their own
    transaction after it). Read routes use `Reader`, which resolves it in their one session."""

    def resolve() -> Caller:
        with database.read() as session:
            return resolve_caller(session, settings, presented)

    return await run_in_threadpool(resolve)


ApiKeyDep = Annotated[Caller, Depends(get_caller)]

Result = TypeVar("Result")


@dataclass(frozen=True)
class Reader:
    """A read route's access to the database: `run(work)` opens one read session in one thread-pool hop,
    resolves the caller there, and calls `work(session, caller)` in it."""

    database: Database
    settings: Settings
    presented_key: str | None
    root_path: str

    async def run(self, work: Callable[[Session, Caller], Result]) -> Result:
        return await run_in_threadpool(self.run_sync, work)

    def run_sync(self, work: Callable[[Session, Caller], Result]) -> Result:
        with self.database.read() as session:
            return work(session, resolve_caller(session, self.settings, self.presented_key))


async def get_reader(request: Request, presented: PresentedKeyDep) -> Reader:
    state = request.app.state
    return Reader(state.database, state.settings, presented, request.scope.get("root_path", ""))


ReaderDep = Annotated[Reader, Depends(get_reader)]
