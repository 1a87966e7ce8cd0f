"""The database controller cache, through the trajectory stage's ControllerCache protocol."""

from datetime import datetime, timezone

from app.controller import CachedController
from app.robot import RobotKinematics
from app.storage import DatabaseControllerCache

ROBOT = RobotKinematics(dt=0.1, v_max=1.0, w_max=2.0)
VERIFIED = datetime(2026, 12, 1, 8, 30, tzinfo=timezone.utc)


def test_controller_cache_put_get_and_replace(db):
    cache = DatabaseControllerCache(db)
    assert cache.get("unicycle-abc") is None

    first = CachedController(key="unicycle-abc", code="class Controller: ...", robot=ROBOT, source="llm",
                             model="qwen3:8b", cases_passed=12, min_rho=0.05, verified_at=VERIFIED)
    cache.put(first)
    assert cache.get("unicycle-abc") == first

    second = first.model_copy(update={"code": "class Controller: pass", "source": "reference", "model": None, "min_rho": None})
    cache.put(second)
    assert cache.get("unicycle-abc") == second
    assert cache.get("unicycle-other") is None


def test_controller_cache_entries_are_seen_through_another_engine(db, database_url):
    from app.storage import Database

    DatabaseControllerCache(db).put(CachedController(key="unicycle-k", code="c", robot=ROBOT, source="llm", cases_passed=3))
    other = Database.from_url(database_url)
    try:
        assert DatabaseControllerCache(other).get("unicycle-k").cases_passed == 3
    finally:
        other.dispose()
