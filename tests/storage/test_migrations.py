"""Alembic is the only way the schema is made: an empty database upgraded to head must match
the models exactly (no pending autogenerate diff), on both backends."""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import pytest
from sqlalchemy import inspect

from app.storage import migrate
from app.storage.engine import make_engine
from app.storage.models import Base
from app.storage.pool import Pool
from app.storage.quality import BEST_STEP_REWARD


def insert_steps(conn, reward: float, n: int = 2) -> None:
    """``n`` stored steps of episode 1, in the columns every revision since the first has."""
    import numpy as np
    from sqlalchemy import text

    from app.game.layout import ACT_DIM, OBS_DIM

    obs = np.ones(OBS_DIM, np.float32).tobytes()
    action = np.full(ACT_DIM, 0.5, np.float32).tobytes()
    for step in range(n):
        conn.execute(
            text(
                "INSERT INTO transitions (episode_id, step, obs, action, reward, next_obs, "
                "terminated, truncated) VALUES (1, :step, :o, :a, :r, :o, false, false)"
            ),
            {"step": step, "o": obs, "a": action, "r": reward},
        )


def test_empty_database_upgrades_to_head_and_matches_the_models(db_url):
    engine = make_engine(db_url)
    try:
        assert migrate.current_revision(engine) is None
        assert migrate.upgrade(engine) == migrate.head_revision()
        tables = set(inspect(engine).get_table_names())
        assert set(Base.metadata.tables) <= tables and "alembic_version" in tables
        assert migrate.pending_diff(engine) == []
        assert migrate.upgrade(engine) == migrate.head_revision()  # idempotent
    finally:
        engine.dispose()


def test_db_upgrade_command_works_from_another_directory(tmp_path):
    url = f"sqlite:///{tmp_path / 'nested' / 'cli.db'}"
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "db", "upgrade", "--database-url", url],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "PYTHONPATH": str(migrate.MIGRATIONS.parents[2])},
    )
    assert done.returncode == 0, done.stderr
    assert migrate.head_revision() in done.stderr
    engine = make_engine(url)
    try:
        assert migrate.current_revision(engine) == migrate.head_revision()
    finally:
        engine.dispose()


@pytest.mark.timeout(60)  # without the lock, PostgreSQL upgrades block each other for good
def test_servers_starting_together_upgrade_one_at_a_time(db_url):
    """Several processes upgrading an empty database at once: one migrates, the rest find it
    done (an advisory lock on PostgreSQL, BEGIN IMMEDIATE on SQLite)."""
    engines = [make_engine(db_url) for _ in range(4)]
    results: list[object] = []

    def upgrade(engine) -> None:
        try:
            results.append(migrate.upgrade(engine))
        except Exception as exc:  # collected and asserted below
            results.append(exc)

    threads = [threading.Thread(target=upgrade, args=(e,)) for e in engines]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    for engine in engines:
        engine.dispose()
    assert results == [migrate.head_revision()] * len(engines)


def test_a_pool_with_episodes_and_steps_upgrades_through_the_table_rebuilds(db_url):
    """Upgrading a populated pool (not only an empty one): the episode-keys migration rebuilds
    ``episodes`` on SQLite, which failed on FOREIGN KEY while ``transitions`` pointed at it."""
    from sqlalchemy import text

    engine = make_engine(db_url)
    try:
        migrate.upgrade(engine, "c4f1a9d2e7b3")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO episodes (id, source, world, sim_version, layout_version, "
                    "total_return, steps, started_at) VALUES (1, 'scripted', 'cluttered', 's', "
                    "'l', 0.0, 2, CURRENT_TIMESTAMP)"
                )
            )
            for step in range(2):
                conn.execute(
                    text(
                        "INSERT INTO transitions (episode_id, step, obs, action, reward, "
                        "next_obs, terminated, truncated) VALUES (1, :step, :b, :b, 1.0, :b, "
                        "false, false)"
                    ),
                    {"step": step, "b": b"\x00" * 8},
                )
        assert migrate.upgrade(engine) == migrate.head_revision()
        with engine.connect() as conn:
            assert conn.execute(text("SELECT count(*) FROM transitions")).scalar() == 2
            assert conn.execute(text("SELECT steps FROM episodes WHERE id = 1")).scalar() == 2
            if engine.dialect.name == "sqlite":  # the keys are on again for this connection
                assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert migrate.pending_diff(engine) == []
    finally:
        engine.dispose()


def test_a_populated_pool_upgrades_to_quality_and_moderation_with_nothing_excluded(db_url):
    """Players, episodes, steps and checkpoints stored before the quality/moderation/credit
    migration: the flags come up false, the old episode gets its quality record afterwards,
    and moderation and the write-back work on the old rows."""
    import numpy as np
    from sqlalchemy import text

    from app.storage.pool import DemoUsage

    engine = make_engine(db_url)
    try:
        migrate.upgrade(engine, "3c9d41a7e2b6")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO players (id, name, token_hash, created_at, last_seen_at) "
                    "VALUES (1, 'ann', 'h', CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                text(
                    "INSERT INTO episodes (id, source, player_id, world, sim_version, "
                    "layout_version, outcome, total_return, steps, started_at) VALUES (1, "
                    "'human', 1, 'cluttered', 's', 'l', 'arrived', 4.0, 2, CURRENT_TIMESTAMP)"
                )
            )
            insert_steps(conn, reward=2.0)
            conn.execute(
                text(
                    "INSERT INTO training_runs (id, world, preset, config, status, step, "
                    "created_at, heartbeat_at) VALUES (1, 'cluttered', 'ddpgfd', '{}', "
                    "'finished', 2, CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                )
            )
        assert migrate.upgrade(engine) == migrate.head_revision()
        assert migrate.pending_diff(engine) == []
    finally:
        engine.dispose()
    pool = Pool(db_url, worlds=("cluttered",))
    try:
        assert pool.excluded_episodes("cluttered") == []
        assert pool.episode_scores([1]) == {}
        assert pool.fill_quality() == 1 and pool.fill_quality() == 0
        (record,) = pool.demonstration_quality()
        assert record["quality"]["return_per_step"] == 2.0
        assert record["quality"]["action_jitter"] == 0.0
        assert record["quality"]["score"] == pytest.approx(2.0 / BEST_STEP_REWARD)
        pool.exclude("player", 1, operator="op", reason="old player")
        assert pool.excluded_episodes("cluttered") == [1]
        pool.add_checkpoint(1, 2, "/c", demo_usage=DemoUsage(*map(np.array, ([1], [3], [0.3]))))
        assert pool.leaderboard("cluttered")[0].used_in_training == 3
    finally:
        pool.close()


def test_the_progress_factor_migration_recomputes_the_old_quality_records(db_url):
    """A record of the earlier formula (an idler's timeout at 0.5) is cleared by the upgrade,
    and the next fill computes it by the current one (0: the drive lost reward every step)."""
    from sqlalchemy import text

    engine = make_engine(db_url)
    try:
        migrate.upgrade(engine, "d438fc2f1c5b")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO episodes (id, source, world, sim_version, layout_version, "
                    "outcome, total_return, steps, started_at) VALUES (1, 'crowd', "
                    "'cluttered', 's', 'l', 'timeout', -6.0, 2, CURRENT_TIMESTAMP)"
                )
            )
            insert_steps(conn, reward=-3.0)
            conn.execute(
                text(
                    "INSERT INTO episode_quality (episode_id, return_per_step, proximity_share, "
                    "action_jitter, score, computed_at) VALUES (1, -3.0, 0, 0, 0.5, "
                    "CURRENT_TIMESTAMP)"
                )
            )
        assert migrate.upgrade(engine) == migrate.head_revision()
    finally:
        engine.dispose()
    pool = Pool(db_url, worlds=("cluttered",))
    try:
        assert pool.episode_scores([1]) == {}
        assert pool.fill_quality() == 1
        assert pool.episode_scores([1]) == {1: 0.0}
    finally:
        pool.close()


def test_the_queued_status_migration_keeps_runs_and_their_children(db_url):
    """The status constraint is rebuilt on a pool whose runs have checkpoints and metrics
    (on SQLite the table is copied with rows pointing at it), and 'queued' is allowed after."""
    from sqlalchemy import text

    engine = make_engine(db_url)
    try:
        migrate.upgrade(engine, "8f3a6c2d9e41")
        with engine.begin() as conn:
            conn.execute(
                text(
                    "INSERT INTO training_runs (world, preset, config, status, step, created_at, "
                    "heartbeat_at) VALUES ('cluttered', 'ddpg', '{}', 'finished', 100, "
                    "CURRENT_TIMESTAMP, CURRENT_TIMESTAMP)"
                )
            )
            run_id = conn.execute(text("SELECT id FROM training_runs")).scalar()
            conn.execute(
                text(
                    "INSERT INTO checkpoints (run_id, step, path, created_at) VALUES "
                    "(:run, 100, 'run-1/step-100.pt', CURRENT_TIMESTAMP)"
                ),
                {"run": run_id},
            )
            conn.execute(
                text(
                    "INSERT INTO metrics (run_id, step, name, value) VALUES (:run, 100, 'q', 0.5)"
                ),
                {"run": run_id},
            )
        assert migrate.upgrade(engine) == migrate.head_revision()
        assert migrate.pending_diff(engine) == []
    finally:
        engine.dispose()
    pool = Pool(db_url, worlds=("cluttered",))
    try:
        assert pool.get_run(run_id)["status"] == "finished"
        assert pool.metrics(run_id, ["q"]) == {"q": [(100, 0.5)]}
        assert len(pool.checkpoints(run_id)) == 1
        assert (
            pool.get_run(pool.create_run("cluttered", "ddpg", {}, status="queued"))["status"]
            == "queued"
        )
    finally:
        pool.close()
