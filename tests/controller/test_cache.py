import json

from app.controller import CachedController, FileControllerCache, robot_model_key
from app.robot import RobotKinematics
from app.controller.cases import CaseLibrary


def entry(key: str, code: str = "class Controller: ...\n") -> CachedController:
    return CachedController(
        key=key, code=code, robot=RobotKinematics(dt=0.1, v_max=3, w_max=5), source="llm", model="m",
        cases_passed=18, min_rho=0.08,
    )


def test_file_cache_round_trips_and_survives_a_restart(tmp_path):
    FileControllerCache(tmp_path).put(entry("unicycle-abc"))
    restarted = FileControllerCache(tmp_path)
    got = restarted.get("unicycle-abc")
    assert got == entry("unicycle-abc").model_copy(update={"verified_at": got.verified_at})
    assert restarted.get("unicycle-other") is None
    assert [path.name for path in tmp_path.iterdir()] == ["unicycle-abc.json"]  # no temp files left


def test_a_newer_put_replaces_the_entry(tmp_path):
    cache = FileControllerCache(tmp_path)
    cache.put(entry("unicycle-abc", "old\n"))
    cache.put(entry("unicycle-abc", "new\n"))
    assert cache.get("unicycle-abc").code == "new\n"


def test_a_corrupt_entry_is_a_miss_not_a_crash(tmp_path):
    (tmp_path / "unicycle-abc.json").write_text("{not json")
    assert FileControllerCache(tmp_path).get("unicycle-abc") is None
    (tmp_path / "unicycle-abc.json").write_text(json.dumps({**json.loads(entry("x").model_dump_json())}))
    assert FileControllerCache(tmp_path).get("unicycle-abc") is None  # a file whose key does not match


def test_the_model_key_changes_with_limits_and_with_the_case_library(library):
    robot = library.robot
    key = robot_model_key(robot, library)
    assert key == robot_model_key(RobotKinematics(dt=0.1, v_max=3.0, w_max=5.0), library)
    assert key != robot_model_key(robot.model_copy(update={"w_max": 4.0}), library)
    assert key != robot_model_key(robot.model_copy(update={"dt": 0.05}), library)
    smaller = CaseLibrary(robot=robot, cases=library.cases[:-1])
    assert key != robot_model_key(robot, smaller)


def test_cache_keys_cannot_name_paths_outside_the_folder(tmp_path):
    import pytest

    with pytest.raises(ValueError):
        FileControllerCache(tmp_path).get("../../etc/passwd")


def test_the_default_folder_reads_no_setting(monkeypatch, tmp_path):
    from pathlib import Path

    from app.controller import default_cache_dir

    monkeypatch.setenv("T3_DATA_DIR", str(tmp_path))  # the composition root passes the configured folder
    assert default_cache_dir() == Path("data") / "controllers"
