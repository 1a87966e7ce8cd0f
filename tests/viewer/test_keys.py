"""The replay page once API keys exist: a tab sees its link's plan and that key's plans, or nothing.

A `ProtocolTab` stands in for the browser; what the server sent it is searched for plan data, so a
refused tab is known to have received none (not only to show none).
"""

import time
from dataclasses import dataclass

import pytest

from app.storage import Database
from app.storage.plans import create_api_key, revoke_api_key
from app.core.viewer_tokens import issue_viewer_token
from app.viewer import DatabasePlanSource, ViewerServer
from app.viewer.access import KeyAccess, Refused
from app.viewer.session import NO_ACCESS
from tests.utils.waiting import wait_for
from tests.utils.viewer_tab import ProtocolTab
from tests.viewer.plans import give_to, older, store_chip_plan, store_household_plan

SECRET = "viewer-secret-for-tests"


@dataclass(frozen=True)
class Keyed:
    alice: str
    bob: str
    unowned: str  # made before the first key
    alice_chip: str
    alice_household: str
    bob_household: str

    def token(self, plan_id: str, owner: str, *, valid_s: float = 60.0) -> str:
        return issue_viewer_token(SECRET, plan_id, owner, valid_s=valid_s)

    def plans(self) -> list[str]:
        return [self.unowned, self.alice_chip, self.alice_household, self.bob_household]


@pytest.fixture
def keyed(db: Database) -> Keyed:
    unowned = store_chip_plan(db, older(300))
    with db.write() as session:
        alice, bob = create_api_key(session, "alice").record.id, create_api_key(session, "bob").record.id
    return Keyed(
        alice, bob, unowned,
        alice_chip=give_to(db, store_chip_plan(db, older(120)), alice),
        alice_household=give_to(db, store_household_plan(db, older(60)), alice),
        bob_household=give_to(db, store_household_plan(db, older(30)), bob),
    )


@pytest.fixture
def keyed_viewer(db, keyed):
    with ViewerServer(DatabasePlanSource(db), port=0, poll_seconds=0.2, token_secret=SECRET) as server:
        yield server


def _opened(viewer: ViewerServer):
    session = viewer.wait_for_session()
    wait_for(lambda: session.access is not None and session.details.content != "### Loading the plan…",
          what="the tab's access decided and shown")
    return session


def _sent(tab: ProtocolTab) -> bytes:
    return b"".join(tab.received)


def _listed(session) -> set[str]:
    return {option.rsplit(" · ", 1)[-1] for option in session.plan_dropdown.options}


def test_a_valid_token_shows_its_plan_and_lists_only_its_keys_plans(keyed_viewer, keyed):
    with ProtocolTab(keyed_viewer.port, plan=keyed.alice_chip,
                     token=keyed.token(keyed.alice_chip, keyed.alice)) as tab:
        session = _opened(keyed_viewer)
        wait_for(lambda: session.shown.plan_id == keyed.alice_chip, what="the token's plan shown")
        assert session.access == KeyAccess(keyed.alice_chip, keyed.alice)
        assert session.scene.get_handle_by_name("/map/regions/wall1") is not None  # the chip map
        assert _listed(session) == {keyed.alice_chip[:8], keyed.alice_household[:8]}
        assert session.show_plan(keyed.bob_household) is False and session.show_plan(keyed.unowned) is False
        assert session.shown.plan_id == keyed.alice_chip
        listed = (keyed.alice_chip[:8].encode(), keyed.alice_household[:8].encode())

        def received_the_picker() -> bytes | None:  # viser sends from its own thread
            sent = _sent(tab)
            return sent if all(plan in sent for plan in listed) else None

        sent = wait_for(received_the_picker, what="the picker's plans sent to the tab")
        assert keyed.bob_household[:8].encode() not in sent and keyed.unowned[:8].encode() not in sent


def test_live_updates_list_new_plans_of_the_tokens_key_only(db, keyed_viewer, keyed):
    with ProtocolTab(keyed_viewer.port, plan=keyed.alice_chip, token=keyed.token(keyed.alice_chip, keyed.alice)):
        session = _opened(keyed_viewer)
        wait_for(lambda: session.shown.plan_id == keyed.alice_chip, what="the token's plan shown")
        bobs = give_to(db, store_chip_plan(db, older(5)), keyed.bob)
        alices = give_to(db, store_chip_plan(db, older(1)), keyed.alice)
        wait_for(lambda: alices[:8] in _listed(session), what="alice's new plan listed")
        assert bobs[:8] not in _listed(session)
        assert session.shown.plan_id == keyed.alice_chip  # a linked tab stays on its plan


def test_the_token_decides_the_plan_whatever_the_plan_parameter_says(keyed_viewer, keyed):
    with ProtocolTab(keyed_viewer.port, plan=keyed.bob_household, token=keyed.token(keyed.alice_chip, keyed.alice)):
        session = _opened(keyed_viewer)
        wait_for(lambda: session.shown.plan_id == keyed.alice_chip, what="the token's plan shown")


def _refused_tab(db, viewer: ViewerServer, keyed: Keyed, token: str | None) -> tuple[Refused, bytes]:
    with ProtocolTab(viewer.port, plan=keyed.alice_chip, token=token) as tab:
        session = _opened(viewer)
        # new plans and attempts during the tab's life must not reach it either
        give_to(db, store_chip_plan(db, older(1)), keyed.alice)
        time.sleep(3 * viewer.poll_seconds)
        assert isinstance(session.access, Refused)
        assert session.shown.plan_id is None and session.shown.track is None
        assert session.scene.get_handle_by_name("/map/ground") is None
        assert session.plan_dropdown.options == (NO_ACCESS,) and session.plan_dropdown.disabled
        assert session.details.content.startswith(f"### {session.access.title}")
        return session.access, _sent(tab)


@pytest.mark.parametrize(("case", "reason"), [
    ("no token", "no-token"),
    ("bad token", "invalid-token"),
    ("expired token", "expired-token"),
    ("revoked key", "inactive-key"),
])
def test_without_a_valid_token_the_tab_gets_a_notice_and_no_plan_data(db, keyed_viewer, keyed, case, reason):
    token = {
        "no token": None,
        "bad token": keyed.token(keyed.alice_chip, keyed.alice)[:-4] + "AAAA",
        "expired token": keyed.token(keyed.alice_chip, keyed.alice, valid_s=-1),
        "revoked key": keyed.token(keyed.alice_chip, keyed.bob),
    }[case]
    if case == "revoked key":
        with db.write() as session:
            assert revoke_api_key(session, keyed.bob)
    refused, sent = _refused_tab(db, keyed_viewer, keyed, token)
    assert refused.reason == reason
    for plan_id in keyed.plans():
        assert plan_id[:8].encode() not in sent, f"{case}: the tab was sent plan {plan_id}"
    for word in (b"Kitchen", b"goal1", b"household", b"Plan not found"):
        assert word not in sent, f"{case}: the tab was sent {word!r}"
    assert refused.title.encode() in sent


def test_with_keys_but_no_secret_the_page_names_the_setting(db, keyed):
    with ViewerServer(DatabasePlanSource(db), port=0, poll_seconds=0.2) as viewer:
        refused, sent = _refused_tab(db, viewer, keyed, keyed.token(keyed.alice_chip, keyed.alice))
    assert refused.reason == "no-secret" and b"T3_VIEWER_TOKEN_SECRET" in sent
    assert keyed.alice_chip[:8].encode() not in sent


def test_source_lists_one_keys_plans_and_the_active_keys(db, keyed):
    source = DatabasePlanSource(db)
    assert [p.id for p in source.recent_plans(of_key=keyed.alice)] == [keyed.alice_household, keyed.alice_chip]
    assert len(source.recent_plans()) == 4
    assert source.plan(keyed.bob_household).owner_key_id == keyed.bob
    assert source.plan(keyed.unowned).owner_key_id is None
    assert source.active_api_keys() == {keyed.alice, keyed.bob}
    with db.write() as session:
        revoke_api_key(session, keyed.bob)
    assert source.active_api_keys() == {keyed.alice}
