"""Scenarios as a resource: a user's maps (owned, versioned, immutable versions) beside the built-ins, and
the one function every reader resolves a scenario through.

    resolved = resolve_scenario(session, "office", owner_key_id=key_id, folder=settings.scenarios_dir)
    resolved = plan_scenario(session, plan, folder=settings.scenarios_dir)   # the version it was planned on

The built-ins are the scenario files of the scenarios folder (`T3_SCENARIOS_DIR`; unset: the package's),
visible to every caller; a user's scenario is visible to its owner only (the API key that made it, or no
key while none exists, as plans are), and its name may not be a built-in's. `PUT` adds a version; a
version is never changed. Archiving hides a scenario from listings and new plans and frees its name
(a new scenario of that name continues its version numbers); plans keep the version they ran on.

Each function runs in the caller's session; the caller owns the unit of work and its commit.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import ColumnElement, func, select
from sqlalchemy.orm import Session

from app.scenarios import (
    Scenario,
    UnknownScenario,
    canonical_document,
    content_hash,
    load_scenario,
    scenario_names,
    scenarios_dir,
)
from app.scenarios._schema import unknown_name_message
from app.storage.models import Plan, ScenarioVersion, UserScenario, utcnow


@dataclass(frozen=True)
class ScenarioPin:
    """What a plan records of the scenario it plans on: the content hash (None: nothing), and a user's map's
    stored version (its row id and number; None for a built-in)."""

    content_hash: str | None = None
    version_id: int | None = None
    version: int | None = None


@dataclass(frozen=True)
class ResolvedScenario:
    """A scenario and which one it is: `version` and `version_id` are None for a built-in."""

    scenario: Scenario
    content_hash: str
    version: int | None = None
    version_id: int | None = None
    archived: bool = False

    @property
    def builtin(self) -> bool:
        return self.version is None

    @property
    def pin(self) -> ScenarioPin:
        """What a plan on this scenario records of it."""
        return ScenarioPin(self.content_hash, self.version_id, self.version)


@dataclass(frozen=True)
class StoredScenario:
    """A user's scenario at one version, as listed and shown."""

    record: UserScenario
    version: ScenarioVersion

    @property
    def scenario(self) -> Scenario:
        return _compiled(self.version.content_hash, self.version.document)


class ScenarioExists(Exception):
    """The owner already has a scenario of that name (make a new version with PUT)."""

    def __init__(self, name: str, latest_version: int) -> None:
        self.name = name
        self.latest_version = latest_version
        super().__init__(f"you already have a scenario '{name}' (version {latest_version})")


def _owned_by(owner_key_id: str | None) -> ColumnElement[bool]:
    return UserScenario.owner_key_id.is_(None) if owner_key_id is None else UserScenario.owner_key_id == owner_key_id


def _lock_name(session: Session, owner_key_id: str | None, name: str) -> None:
    # NULL owners are distinct in a unique constraint, so on PostgreSQL two anonymous creations of one name
    # queue on an advisory lock; SQLite's BEGIN IMMEDIATE already serialises every write.
    if session.get_bind().dialect.name == "postgresql":
        digest = hashlib.sha256(f"scenario\0{owner_key_id}\0{name}".encode()).digest()
        session.execute(select(func.pg_advisory_xact_lock(int.from_bytes(digest[:8], "big", signed=True))))


def _record(session: Session, name: str, owner_key_id: str | None) -> UserScenario | None:
    return session.scalars(select(UserScenario).where(_owned_by(owner_key_id), UserScenario.name == name)).first()


def _add_version(session: Session, record: UserScenario, version: int, scenario: Scenario) -> StoredScenario:
    document = canonical_document(scenario)
    row = ScenarioVersion(scenario_id=record.id, version=version, document=document, content_hash=content_hash(document))
    record.latest_version = version
    record.updated_at = utcnow()
    session.add(row)
    session.flush()
    return StoredScenario(record, row)


def create_scenario(session: Session, scenario: Scenario, *, owner_key_id: str | None) -> StoredScenario:
    """Store a new scenario (version 1, or the next number of an archived one of that name);
    `ScenarioExists` while the owner has a live one of that name."""
    _lock_name(session, owner_key_id, scenario.name)
    record = _record(session, scenario.name, owner_key_id)
    if record is not None and record.archived_at is None:
        raise ScenarioExists(scenario.name, record.latest_version)
    if record is None:
        record = UserScenario(owner_key_id=owner_key_id, name=scenario.name, latest_version=0)
        session.add(record)
        session.flush()
    record.archived_at = None
    return _add_version(session, record, record.latest_version + 1, scenario)


def add_version(session: Session, scenario: Scenario, *, owner_key_id: str | None) -> StoredScenario | None:
    """A new version of the owner's live scenario `scenario.name`; None when there is none."""
    _lock_name(session, owner_key_id, scenario.name)
    record = _record(session, scenario.name, owner_key_id)
    if record is None or record.archived_at is not None:
        return None
    return _add_version(session, record, record.latest_version + 1, scenario)


def get_scenario(
    session: Session, name: str, *, owner_key_id: str | None, version: int | None = None
) -> StoredScenario | None:
    """The owner's scenario `name` at `version`, or at its newest while it is live (None: no such one).
    An archived scenario's versions stay readable by number: plans made on them name them."""
    record = _record(session, name, owner_key_id)
    if record is None or (record.archived_at is not None and version is None):
        return None
    row = session.scalars(
        select(ScenarioVersion).where(
            ScenarioVersion.scenario_id == record.id, ScenarioVersion.version == (version or record.latest_version)
        )
    ).first()
    return None if row is None else StoredScenario(record, row)


def list_scenarios(session: Session, *, owner_key_id: str | None) -> list[StoredScenario]:
    """The owner's live scenarios at their newest version, by name."""
    rows = session.execute(
        select(UserScenario, ScenarioVersion)
        .join(ScenarioVersion, ScenarioVersion.scenario_id == UserScenario.id)
        .where(
            _owned_by(owner_key_id), UserScenario.archived_at.is_(None),
            ScenarioVersion.version == UserScenario.latest_version,
        )
        .order_by(UserScenario.name)
    )
    return [StoredScenario(record, version) for record, version in rows]


def archive_scenario(session: Session, name: str, *, owner_key_id: str | None) -> UserScenario | None:
    """Archive the owner's live scenario `name`; None when there is none."""
    record = _record(session, name, owner_key_id)
    if record is None or record.archived_at is not None:
        return None
    record.archived_at = utcnow()
    return record


def assign_unowned_scenarios(session: Session, key_id: str) -> tuple[int, list[str]]:
    """Give the scenarios made while no key existed to the key `key_id` (as `assign_unowned_plans` does
    with plans): how many it was given, and the names it kept apart because the key has one of that name."""
    taken = set(session.scalars(select(UserScenario.name).where(UserScenario.owner_key_id == key_id)))
    given, clashing = 0, []
    for record in session.scalars(select(UserScenario).where(UserScenario.owner_key_id.is_(None)).order_by(UserScenario.name)):
        if record.name in taken:
            clashing.append(record.name)
            continue
        record.owner_key_id = key_id
        given += 1
    return given, clashing


# --- resolution ---------------------------------------------------------------------------------------


def resolve_scenario(
    session: Session,
    name: str,
    *,
    owner_key_id: str | None,
    version: int | None = None,
    folder: Path | str | None = None,
) -> ResolvedScenario:
    """The scenario a caller means by `name`: a built-in of the scenarios `folder`, else the caller's own
    at `version` (None: the newest). `UnknownScenario` (with "Did you mean ...?") when neither exists; a
    built-in has no versions, so a `version` with a built-in's name is unknown too."""
    builtins = scenario_names(folder)
    if name in builtins and version is None:
        return _builtin(name, folder)
    stored = get_scenario(session, name, owner_key_id=owner_key_id, version=version) if name not in builtins else None
    if stored is None:
        if version is not None and (name in builtins or _record(session, name, owner_key_id) is not None):
            raise UnknownScenario(f"scenario '{name}' has no version {version}", file=scenarios_dir(folder))
        known = sorted({*builtins, *(item.record.name for item in list_scenarios(session, owner_key_id=owner_key_id))})
        raise UnknownScenario(unknown_name_message("scenario", name, known), file=scenarios_dir(folder))
    return _resolved(stored.version, archived=stored.record.archived_at is not None)


def plan_scenario(session: Session, plan: Plan | str, *, folder: Path | str | None = None) -> ResolvedScenario | None:
    """The scenario `plan` (a row or an id; None: no such plan) was planned on: its recorded version of a
    user's scenario (archived or not, whatever was added since), or the built-in of its name. The worker,
    the replay page and any re-verification read a plan's map through this."""
    if isinstance(plan, str):
        found = session.get(Plan, plan)
        if found is None:
            return None
        plan = found
    if plan.scenario_version_id is not None:
        row = session.get(ScenarioVersion, plan.scenario_version_id)
        assert row is not None  # a foreign key
        record = session.get(UserScenario, row.scenario_id)
        return _resolved(row, archived=record is not None and record.archived_at is not None)
    return _builtin(plan.scenario, folder)


def _resolved(row: ScenarioVersion, *, archived: bool) -> ResolvedScenario:
    return ResolvedScenario(
        _compiled(row.content_hash, row.document), row.content_hash, version=row.version, version_id=row.id,
        archived=archived,
    )


_compiled_lock = threading.Lock()
_compiled_cache: dict[str, Scenario] = {}
_COMPILED_MAX = 128


def _compiled(digest: str, document: dict) -> Scenario:
    """The stored document as a `Scenario`, once per process per content hash (versions never change).

    A stored document passed validation when it was written; it is only parsed again here."""
    with _compiled_lock:
        cached = _compiled_cache.get(digest)
    if cached is not None:
        return cached
    scenario = Scenario.model_validate(document)
    scenario.rule_formulas()
    with _compiled_lock:
        if len(_compiled_cache) >= _COMPILED_MAX:
            _compiled_cache.pop(next(iter(_compiled_cache)))
        return _compiled_cache.setdefault(digest, scenario)


_builtin_lock = threading.Lock()
_builtin_cache: dict[tuple[str, str], tuple[tuple[tuple[int, int], ...], ResolvedScenario]] = {}


def builtin_resolved(name: str, folder: Path | str | None = None) -> ResolvedScenario:
    """The built-in scenario `name` of the folder and its content hash, parsed again only when its file changed."""
    return _builtin(name, folder)


def _builtin(name: str, folder: Path | str | None) -> ResolvedScenario:
    directory = scenarios_dir(folder)
    files = [path for path in directory.glob(f"{name}.*") if path.stem == name]
    stamp = tuple((path.stat().st_mtime_ns, path.stat().st_size) for path in files)
    key = (str(directory.resolve()), name)
    with _builtin_lock:
        cached = _builtin_cache.get(key)
    if cached is not None and cached[0] == stamp:
        return cached[1]
    scenario = load_scenario(name, folder)
    resolved = ResolvedScenario(scenario, content_hash(canonical_document(scenario)))
    with _builtin_lock:
        _builtin_cache[key] = (stamp, resolved)
    return resolved
