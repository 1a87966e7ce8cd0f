"""User scenarios in the database (SQLite and PostgreSQL): owned, versioned, immutable, archived, and
resolved for a plan at the version it was planned on."""

import pytest

from app.core.config import Settings
from app.domain import PlanRequest
from app.scenarios import ScenarioLimits, UnknownScenario, validate_document
from app.storage import Plan
from app.storage import scenarios as store
from app.storage.plans import create_api_key, create_plan
from tests.utils.user_maps import office

LIMITS = ScenarioLimits.from_settings(Settings())


def _office(**changes):
    return validate_document(office(**changes), limits=LIMITS)


def _two_keys(db):
    with db.write() as session:
        return create_api_key(session, "alice").record.id, create_api_key(session, "bob").record.id


def test_versions_are_numbered_per_owner_and_never_change(db):
    alice, bob = _two_keys(db)
    with db.write() as session:
        first = store.create_scenario(session, _office(), owner_key_id=alice)
        first_hash = first.version.content_hash
        with pytest.raises(store.ScenarioExists):
            store.create_scenario(session, _office(), owner_key_id=alice)
        store.create_scenario(session, _office(), owner_key_id=bob)
        second = store.add_version(session, _office(title="Office floor, rearranged"), owner_key_id=alice)
        assert (first.version.version, second.version.version) == (1, 2)
        assert store.add_version(session, _office(name="nowhere"), owner_key_id=alice) is None
    with db.read() as session:
        old = store.get_scenario(session, "office", owner_key_id=alice, version=1)
        assert old.version.content_hash == first_hash and old.scenario.title == "Office floor"
        assert store.get_scenario(session, "office", owner_key_id=alice).scenario.title == "Office floor, rearranged"
        assert store.get_scenario(session, "office", owner_key_id=bob).version.version == 1
        assert store.get_scenario(session, "office", owner_key_id=None) is None
        assert store.get_scenario(session, "office", owner_key_id=alice, version=3) is None


def test_resolution_prefers_built_ins_and_suggests_close_names(db):
    alice, bob = _two_keys(db)
    with db.write() as session:
        store.create_scenario(session, _office(), owner_key_id=alice)
    with db.read() as session:
        builtin = store.resolve_scenario(session, "household", owner_key_id=bob)
        assert builtin.builtin and len(builtin.content_hash) == 64
        mine = store.resolve_scenario(session, "office", owner_key_id=alice)
        assert (mine.version, mine.builtin, mine.scenario.region("Pillar").kind) == (1, False, "obstacle")
        with pytest.raises(UnknownScenario, match=r"unknown scenario 'office'\. Known: chip, household, navigation$"):
            store.resolve_scenario(session, "office", owner_key_id=bob)
        with pytest.raises(UnknownScenario, match="Did you mean 'office'"):
            store.resolve_scenario(session, "offise", owner_key_id=alice)
        with pytest.raises(UnknownScenario, match="scenario 'office' has no version 7"):
            store.resolve_scenario(session, "office", owner_key_id=alice, version=7)


def test_a_plan_resolves_the_version_it_was_planned_on_after_an_edit_and_an_archive(db):
    alice, _ = _two_keys(db)
    with db.write() as session:
        stored = store.create_scenario(session, _office(), owner_key_id=alice)
        resolved = store.resolve_scenario(session, "office", owner_key_id=alice)
        plan = create_plan(
            session, PlanRequest(scenario="office", stl="eventually[0,20](in(MeetingRoom))"), owner_key_id=alice
        ).plan
        plan.scenario_version_id, plan.scenario_version, plan.scenario_hash = (
            resolved.version_id, resolved.version, resolved.content_hash
        )
        plan_id = plan.id
        moved = office()
        moved["regions"][1]["polygon"] = [[8, 5], [11, 5], [11, 7], [8, 7]]
        store.add_version(session, validate_document(moved, limits=LIMITS), owner_key_id=alice)
        assert store.archive_scenario(session, "office", owner_key_id=alice) is not None
    with db.read() as session:
        planned = store.plan_scenario(session, plan_id)
        assert store.plan_scenario(session, "0" * 32) is None
        assert store.plan_scenario(session, session.get(Plan, plan_id)) == planned
        assert (planned.version, planned.archived, planned.content_hash) == (1, True, stored.version.content_hash)
        assert planned.scenario.region("MeetingRoom").polygon.vertices[0] == (7.0, 5.0)
        assert store.list_scenarios(session, owner_key_id=alice) == []
    with db.write() as session:
        again = store.create_scenario(session, _office(), owner_key_id=alice)
        assert again.version.version == 3 and again.record.archived_at is None


def test_anonymous_scenarios_are_kept_apart_from_keyed_ones(db):
    alice, _ = _two_keys(db)
    with db.write() as session:
        store.create_scenario(session, _office(), owner_key_id=None)
        with pytest.raises(store.ScenarioExists):
            store.create_scenario(session, _office(), owner_key_id=None)
    with db.read() as session:
        assert [item.record.name for item in store.list_scenarios(session, owner_key_id=None)] == ["office"]
        assert store.list_scenarios(session, owner_key_id=alice) == []


def test_scenarios_made_before_the_first_key_can_be_given_to_a_key(db):
    alice, _ = _two_keys(db)
    with db.write() as session:
        store.create_scenario(session, _office(), owner_key_id=None)
        store.create_scenario(session, _office(name="warehouse"), owner_key_id=None)
        store.create_scenario(session, _office(), owner_key_id=alice)
        assert store.assign_unowned_scenarios(session, alice) == (1, ["office"])
    with db.read() as session:
        assert [item.record.name for item in store.list_scenarios(session, owner_key_id=alice)] == ["office", "warehouse"]
        assert [item.record.name for item in store.list_scenarios(session, owner_key_id=None)] == ["office"]


def test_concurrent_new_versions_get_distinct_numbers(db):
    import threading

    alice, _ = _two_keys(db)
    with db.write() as session:
        store.create_scenario(session, _office(), owner_key_id=alice)
    made, failed = [], []

    def put(title: str) -> None:
        try:
            with db.write() as session:
                made.append(store.add_version(session, _office(title=title), owner_key_id=alice).version.version)
        except Exception as exc:  # an integrity error would be a lost version
            failed.append(exc)

    threads = [threading.Thread(target=put, args=(f"edit {i}",)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=30)
    assert failed == [] and sorted(made) == [2, 3, 4, 5]
