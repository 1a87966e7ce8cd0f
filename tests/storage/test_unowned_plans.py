"""`assign_unowned_plans`: the plans from before the first API key get an owner, on SQLite and PostgreSQL."""

from app.storage import Plan
from app.storage.plans import assign_unowned_plans, create_api_key, revoke_api_key
from tests.storage.databases import add_plans, make_request


def _set(db, plan_id: str, **values) -> None:
    with db.write() as session:
        plan = session.get(Plan, plan_id)
        for name, value in values.items():
            setattr(plan, name, value)


def _owners(db, plan_ids: list[str]) -> dict[str, tuple[str | None, str | None]]:
    with db.read() as session:
        return {pid: (session.get(Plan, pid).owner_key_id, session.get(Plan, pid).idempotency_key) for pid in plan_ids}


def test_unowned_plans_go_to_the_key_and_a_clashing_idempotency_key_is_dropped(db):
    clashing, kept, plain, alices, bobs = add_plans(db, [make_request() for _ in range(5)])
    with db.write() as session:
        alice, bob = create_api_key(session, "alice").record.id, create_api_key(session, "bob").record.id
    _set(db, clashing, idempotency_key="nightly")
    _set(db, kept, idempotency_key="weekly")
    _set(db, alices, owner_key_id=alice, idempotency_key="nightly")
    _set(db, bobs, owner_key_id=bob, idempotency_key="weekly")
    with db.write() as session:
        assert assign_unowned_plans(session, alice) == 3
    assert _owners(db, [clashing, kept, plain, alices, bobs]) == {
        clashing: (alice, None), kept: (alice, "weekly"), plain: (alice, None),
        alices: (alice, "nightly"), bobs: (bob, "weekly"),
    }
    with db.write() as session:
        assert assign_unowned_plans(session, bob) == 0


def test_an_unknown_or_revoked_key_gets_nothing(db):
    [plan_id] = add_plans(db, [make_request()])
    with db.write() as session:
        revoked = create_api_key(session, "old").record.id
        revoke_api_key(session, revoked)
    with db.write() as session:
        assert assign_unowned_plans(session, "doesnotexist") is None
        assert assign_unowned_plans(session, revoked) is None
    assert _owners(db, [plan_id]) == {plan_id: (None, None)}
