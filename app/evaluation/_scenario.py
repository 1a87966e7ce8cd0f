"""The scenario an evaluation's plans are pinned to, as the API pins a plan's.

A built-in is recorded by its content hash. A user's map (`t3 eval --scenario-file`) is stored in the
evaluation database as an anonymous scenario (`app.storage.scenarios`): the same file again reuses its
newest version, an edited one adds the next. Each plan records that version, so the worker runs on it
and the replay page and any re-verification read the map the plan ran on, whatever the file holds later.
"""

from sqlalchemy.orm import Session

from app.scenarios import Scenario, canonical_document, content_hash
from app.storage.scenarios import ScenarioPin, add_version, create_scenario, get_scenario


def scenario_hash(scenario: Scenario) -> str:
    return content_hash(canonical_document(scenario))


def pin_scenario(session: Session, scenario: Scenario, *, user_map: bool) -> ScenarioPin:
    """The pin of a built-in (its hash), or of a user's map stored (or found) in the database of `session`."""
    digest = scenario_hash(scenario)
    if not user_map:
        return ScenarioPin(digest)
    stored = get_scenario(session, scenario.name, owner_key_id=None)
    if stored is None:
        stored = create_scenario(session, scenario, owner_key_id=None)
    elif stored.version.content_hash != digest:
        added = add_version(session, scenario, owner_key_id=None)
        assert added is not None  # get_scenario found it live, in this same transaction
        stored = added
    return ScenarioPin(digest, stored.version.id, stored.version.version)
