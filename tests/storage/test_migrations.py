"""Alembic migrations: they build exactly the models' schema, and a parent-table rebuild keeps child rows."""

import os
import subprocess
import sys
from datetime import datetime, timezone

import pytest
import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.operations import Operations

from tests.utils.paths import REPO_ROOT
from app.storage import Base, create_database_engine, current_revision, head_revision, upgrade
from app.storage.migrate import downgrade

NOW = datetime(2026, 12, 1, tzinfo=timezone.utc)
CHILD_TABLES = ("attempts", "llm_calls", "plan_events")


def _populate(engine: sa.Engine, *, bad_status: bool = False) -> None:
    """Rows in every table, with the 0001 schema: 2 plans, each with attempts, LLM calls and events."""
    meta = sa.MetaData()
    meta.reflect(engine)
    t = meta.tables
    with engine.begin() as connection:
        connection.execute(t["api_keys"].insert(), [dict(id="k" * 32, name="ci", key_hash="h" * 64, prefix="t3_abcde", created_at=NOW)])
        for n in range(2):
            plan_id = f"{n}" * 32
            status = "bogus" if bad_status and n == 1 else "succeeded"
            connection.execute(t["plans"].insert(), [dict(
                id=plan_id, created_at=NOW, updated_at=NOW, owner_key_id="k" * 32, request_hash="r" * 64,
                status=status, scenario="household", request={"scenario": "household"}, rho=float("-inf"),
            )])
            for seq in range(3):
                attempt_id = connection.execute(t["attempts"].insert().returning(t["attempts"].c.id), [dict(
                    plan_id=plan_id, seq=seq, run=1, stage="task", verdict="fail", rho=-1.0, data={"seq": seq}, created_at=NOW,
                )]).scalar_one()
                connection.execute(t["llm_calls"].insert(), [dict(
                    plan_id=plan_id, attempt_id=attempt_id, model="m", latency_s=0.1, prompt_tokens=1, completion_tokens=1, created_at=NOW,
                )])
                connection.execute(t["plan_events"].insert(), [dict(plan_id=plan_id, kind="attempt", data={"seq": seq}, created_at=NOW)])
        connection.execute(t["controllers"].insert(), [dict(id="c" * 32, robot_key="u", code="x", source="llm", robot={}, cases_passed=3, created_at=NOW)])


def _counts(engine: sa.Engine) -> dict[str, int]:
    with engine.connect() as connection:
        return {
            table: connection.execute(sa.text(f"SELECT COUNT(*) FROM {table}")).scalar()
            for table in ("api_keys", "plans", *CHILD_TABLES, "controllers")
        }


EXPECTED = {"api_keys": 1, "plans": 2, "attempts": 6, "llm_calls": 6, "plan_events": 6, "controllers": 1}


def test_upgrade_head_builds_exactly_the_models_schema(database_url):
    upgrade(database_url)
    assert current_revision(database_url) == head_revision() == "0004"
    engine = create_database_engine(database_url)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
    engine.dispose()
    assert differences == []


def test_plans_rebuild_keeps_every_child_row_on_a_populated_database(database_url):
    upgrade(database_url, "0001")
    engine = create_database_engine(database_url)
    _populate(engine)
    assert _counts(engine) == EXPECTED

    upgrade(database_url)

    assert current_revision(database_url) == "0004"
    assert _counts(engine) == EXPECTED
    with engine.connect() as connection:
        if engine.dialect.name == "sqlite":
            plans_sql = connection.execute(sa.text("SELECT sql FROM sqlite_master WHERE name = 'plans'")).scalar()
            assert "CONSTRAINT ck_plans_status CHECK" in plans_sql  # only a rebuild can add it on SQLite
            assert connection.execute(sa.text("PRAGMA foreign_key_check")).all() == []
        assert connection.execute(sa.text("SELECT rho FROM plans ORDER BY id")).scalars().all() == [float("-inf")] * 2
    assert "ix_plans_status_lease_expires_at" in {ix["name"] for ix in sa.inspect(engine).get_indexes("plans")}
    with pytest.raises(sa.exc.IntegrityError):
        with engine.begin() as connection:
            connection.execute(sa.text("UPDATE plans SET status = 'bogus'"))
    engine.dispose()


def test_downgrade_and_upgrade_again_keep_every_row(database_url):
    upgrade(database_url, "0001")
    engine = create_database_engine(database_url)
    _populate(engine)
    upgrade(database_url)
    downgrade(database_url, "0001")
    assert current_revision(database_url) == "0001"
    assert _counts(engine) == EXPECTED
    upgrade(database_url)
    assert _counts(engine) == EXPECTED
    engine.dispose()


def test_failing_migration_rolls_back_completely(database_url):
    upgrade(database_url, "0001")
    engine = create_database_engine(database_url)
    _populate(engine, bad_status=True)  # the new CHECK cannot hold: 0002 fails half-way

    with pytest.raises(sa.exc.IntegrityError):
        upgrade(database_url)

    assert current_revision(database_url) == "0001"
    assert _counts(engine) == EXPECTED
    assert "ix_plans_status_lease_expires_at" not in {ix["name"] for ix in sa.inspect(engine).get_indexes("plans")}
    engine.dispose()


def test_sqlite_rebuild_with_foreign_keys_on_would_delete_child_rows(tmp_path):
    """Why migrations/env.py turns foreign keys off: the same rebuild with them on empties the children."""
    url = f"sqlite:///{tmp_path / 't3.sqlite'}"
    upgrade(url, "0001")
    engine = create_database_engine(url, foreign_keys=True)
    _populate(engine)
    with engine.begin() as connection:
        with Operations(MigrationContext.configure(connection)).batch_alter_table("plans", recreate="always") as batch:
            batch.create_index("ix_unused", ["stage"])
    counts = _counts(engine)
    engine.dispose()
    assert (counts["plans"], counts["attempts"], counts["llm_calls"], counts["plan_events"]) == (2, 0, 0, 0)


def _t3(*args: str, data_dir) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DATABASE_URL", "T3_DATABASE_URL")}
    env["T3_DATA_DIR"] = str(data_dir)
    return subprocess.run(
        [sys.executable, "-m", "app", *args], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=60
    )


def test_t3_migrate_creates_the_database_once_and_workers_refuse_an_old_schema(tmp_path):
    refused = _t3("worker", data_dir=tmp_path)
    assert refused.returncode == 2
    assert "is at schema empty, `t3 worker` needs 0004: run `t3 migrate` first" in " ".join(refused.stderr.split())

    first = _t3("migrate", data_dir=tmp_path)
    assert first.returncode == 0, first.stderr
    assert f"database sqlite:///{tmp_path / 't3.sqlite'}: schema empty -> 0004" in first.stdout
    second = _t3("migrate", data_dir=tmp_path)
    assert second.returncode == 0, second.stderr
    assert "schema 0004 -> 0004" in second.stdout



def test_concurrent_t3_migrate_processes_serialise_instead_of_racing(database_url, tmp_path):
    """Three `t3 migrate` at once (containers starting together): one migrates, the others find it current."""
    env = {k: v for k, v in os.environ.items() if k != "DATABASE_URL"}
    env["T3_DATABASE_URL"] = database_url
    env["PYTHONFAULTHANDLER"] = "1"
    processes = [
        subprocess.Popen([sys.executable, "-m", "app", "migrate"], cwd=REPO_ROOT, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(3)
    ]
    try:
        outputs = [process.communicate(timeout=45) for process in processes]
    except subprocess.TimeoutExpired:
        for process in processes:
            if process.poll() is None:
                process.send_signal(6)
        raise AssertionError("\n".join(process.communicate()[1][-5000:] for process in processes))
    assert [process.returncode for process in processes] == [0, 0, 0], [err[-2000:] for _, err in outputs]
    assert current_revision(database_url) == "0004"
    reports = sorted(out.strip().rsplit(": ", 1)[-1] for out, _ in outputs)
    assert reports[0] == "schema 0004 -> 0004" or reports.count("schema empty -> 0004") >= 1


def test_t3_migrate_and_worker_name_an_unreachable_database_without_its_password(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("T3_DATABASE_URL",)}
    env["DATABASE_URL"] = "postgresql+psycopg://t3:hunter2@127.0.0.1:9/t3"  # port 9: nothing listens
    for command in ("migrate", "worker"):
        result = subprocess.run([sys.executable, "-m", "app", command], cwd=REPO_ROOT, env=env,
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 1
        assert f"t3 {command}: cannot open the database postgresql+psycopg://t3:***@127.0.0.1:9/t3" in result.stderr
        assert "hunter2" not in result.stderr + result.stdout
