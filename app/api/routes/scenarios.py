"""Scenarios: the maps plans run in. The built-ins are everyone's; a user's own are owned by the API key
that made them, versioned (`PUT` adds a version, a version never changes) and archived by `DELETE`."""

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.api.catalog import ScenarioCatalog
from app.api.deps import ApiKeyDep, Caller, DatabaseDep, ReaderDep, ScenariosDep
from app.api.problems import Problem, problem_responses
from app.api.schemas import ScenarioPublic, ScenariosPublic
from app.scenarios import (
    Scenario,
    ScenarioInvalid,
    UnknownScenario,
    example_formulas,
    read_document,
)
from app.storage import scenarios as store
from app.storage.scenarios import ResolvedScenario, StoredScenario

router = APIRouter(prefix="/scenarios", tags=["scenarios"])

YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml")
_DOCUMENT_BODY = {
    "requestBody": {
        "required": True,
        "description": "a scenario document (the schema of the built-in scenario files), as JSON or as YAML "
        "with `content-type: application/yaml`",
        "content": {
            "application/json": {"schema": {"type": "object"}},
            "application/yaml": {"schema": {"type": "string"}},
        },
    }
}
VersionQuery = Annotated[int | None, Query(ge=1, le=1_000_000, description="a version of a user's scenario (default: the newest)")]


def _public(
    scenario: Scenario, *, digest: str, version: int | None = None, latest: int | None = None,
    created_at: datetime | None = None, archived: bool = False,
) -> ScenarioPublic:
    return ScenarioPublic(
        name=scenario.name,
        title=scenario.title,
        description=scenario.description,
        bounds=scenario.bounds,
        robot=scenario.robot,
        regions=scenario.regions,
        rules=scenario.rules,
        environment=scenario.describe(),
        builtin=version is None,
        version=version,
        latest_version=latest,
        content_hash=digest,
        created_at=created_at,
        archived=archived,
        examples=example_formulas(scenario),
    )


_BUILTIN_PUBLIC: dict[str, ScenarioPublic] = {}  # by content hash: a built-in's resource changes with its file only
_BUILTIN_PUBLIC_MAX = 64


def _builtin_public(resolved: ResolvedScenario) -> ScenarioPublic:
    public = _BUILTIN_PUBLIC.get(resolved.content_hash)
    if public is None:
        if len(_BUILTIN_PUBLIC) >= _BUILTIN_PUBLIC_MAX:
            _BUILTIN_PUBLIC.pop(next(iter(_BUILTIN_PUBLIC)))
        public = _BUILTIN_PUBLIC[resolved.content_hash] = _public(resolved.scenario, digest=resolved.content_hash)
    return public


def _stored_public(stored: StoredScenario) -> ScenarioPublic:
    return _public(
        stored.scenario, digest=stored.version.content_hash, version=stored.version.version,
        latest=stored.record.latest_version, created_at=stored.version.created_at,
        archived=stored.record.archived_at is not None,
    )


def _location(name: str, version: int) -> str:
    return f"/scenarios/{name}?version={version}"


def _unknown(name: str, message: str | None = None) -> Problem:
    return Problem(
        404, "unknown-scenario", message or f"There is no scenario {name!r} (for this API key).", title="Unknown scenario"
    )


async def _document(request: Request, scenarios: ScenarioCatalog, *, path_name: str | None = None) -> Scenario:
    """The request body as a checked scenario (the same checks and words as `t3 scenarios validate`)."""
    media_type = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    media: Literal["yaml", "json"]
    if media_type in YAML_TYPES:
        media = "yaml"
    elif media_type == "application/json" or media_type.endswith("+json"):
        media = "json"
    else:
        raise Problem(
            415, "unsupported-media-type",
            f"Send a scenario as application/json or application/yaml, not {media_type[:80]!r}.",
            title="Unsupported media type",
        )
    body = await request.body()
    reserved = await run_in_threadpool(scenarios.builtin_names)
    try:
        scenario = await run_in_threadpool(
            read_document, body, media=media, limits=scenarios.limits, reserved=reserved
        )
    except ScenarioInvalid as invalid:
        raise _invalid(invalid) from None
    if path_name is not None and scenario.name != path_name:
        raise Problem(
            422, "scenario-name-mismatch",
            f"The document is named {scenario.name!r} but was sent to /scenarios/{path_name}; a version keeps its "
            "scenario's name.",
            title="Scenario name does not match the path", field="name",
        )
    return scenario


def _invalid(invalid: ScenarioInvalid) -> Problem:
    extensions: dict[str, Any] = {
        key: value
        for key, value in (("field", invalid.path), ("setting", invalid.setting), ("column", invalid.column))
        if value is not None
    }
    return Problem(422, invalid.code, str(invalid), title="Scenario refused", **extensions)


@router.get("", responses=problem_responses(401))
async def get_scenarios(reader: ReaderDep, scenarios: ScenariosDep) -> ScenariosPublic:
    """List the scenarios a plan may name: the built-ins and your own (at their newest version)."""

    def read(session: Session, caller: Caller) -> ScenariosPublic:
        data = [_builtin_public(resolved) for resolved in scenarios.builtins()]
        data += [_stored_public(stored) for stored in store.list_scenarios(session, owner_key_id=caller.key_id)]
        return ScenariosPublic(data=data, count=len(data))

    return await reader.run(read)


@router.post(
    "", status_code=201, openapi_extra=_DOCUMENT_BODY, responses=problem_responses(401, 409, 413, 422),
)
async def create_scenario(
    request: Request, response: Response, caller: ApiKeyDep, database: DatabaseDep, scenarios: ScenariosDep
) -> ScenarioPublic:
    """Make a scenario of your own (version 1): 201 with the stored scenario, or 422 naming the field at fault."""
    scenario = await _document(request, scenarios)

    def store_it() -> ScenarioPublic:
        with database.write() as session:
            try:
                return _stored_public(store.create_scenario(session, scenario, owner_key_id=caller.key_id))
            except store.ScenarioExists as exists:
                raise Problem(
                    409, "scenario-exists",
                    f"You already have a scenario {exists.name!r} (version {exists.latest_version}); PUT "
                    f"/scenarios/{exists.name} makes a new version.",
                    title="Scenario already exists", latest_version=exists.latest_version,
                ) from None

    public = await run_in_threadpool(store_it)
    response.headers["Location"] = _location(public.name, public.version or 1)
    return public


@router.put("/{name}", openapi_extra=_DOCUMENT_BODY, responses=problem_responses(401, 404, 413, 422))
async def put_scenario(
    name: str, request: Request, response: Response, caller: ApiKeyDep, database: DatabaseDep, scenarios: ScenariosDep
) -> ScenarioPublic:
    """Make a new version of your scenario `name`; earlier versions, and the plans made on them, stay as they were."""
    scenario = await _document(request, scenarios, path_name=name)

    def store_it() -> ScenarioPublic:
        with database.write() as session:
            stored = store.add_version(session, scenario, owner_key_id=caller.key_id)
            if stored is None:
                raise _unknown(name, f"There is no scenario {name!r} (for this API key); POST /scenarios makes one.")
            return _stored_public(stored)

    public = await run_in_threadpool(store_it)
    response.headers["Location"] = _location(public.name, public.version or 1)
    return public


@router.get("/{name}", responses=problem_responses(401, 404, 422))
async def get_scenario(
    name: str, reader: ReaderDep, scenarios: ScenariosDep, version: VersionQuery = None
) -> ScenarioPublic:
    """A scenario: bounds, robot, regions and standing rules; `?version=N` for an earlier version of your own."""

    def read(session: Session, caller: Caller) -> ScenarioPublic:
        try:
            resolved = scenarios.resolve(name, owner_key_id=caller.key_id, version=version, session=session)
        except UnknownScenario as exc:
            raise _unknown(name, exc.message) from None
        if resolved.builtin:
            return _builtin_public(resolved)
        stored = store.get_scenario(session, name, owner_key_id=caller.key_id, version=resolved.version)
        assert stored is not None  # resolved in this same session
        return _stored_public(stored)

    return await reader.run(read)


@router.delete("/{name}", status_code=204, responses=problem_responses(401, 404, 409))
def delete_scenario(name: str, caller: ApiKeyDep, database: DatabaseDep, scenarios: ScenariosDep) -> Response:
    """Archive your scenario `name`: it leaves the list and new plans cannot name it, while the plans made
    on it keep the version they were planned on (their replay and re-verification still read it)."""
    if name in scenarios.builtin_names():
        raise Problem(
            409, "builtin-scenario", f"{name!r} is a built-in scenario; only your own scenarios can be deleted.",
            title="Built-in scenario",
        )
    with database.write() as session:
        if store.archive_scenario(session, name, owner_key_id=caller.key_id) is None:
            raise _unknown(name)
    return Response(status_code=204)
