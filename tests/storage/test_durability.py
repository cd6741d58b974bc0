"""A writer killed with SIGKILL loses at most the batch it had not committed: what was
committed is there whole, nothing half-written is, the SQLite file is intact, and the episode
it left open is marked aborted at the next start."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import text

from app.storage.pool import Pool
from tests.storage.conftest import WORLDS

BATCH = 1_500
"""Large, so that the kill most likely lands inside a transaction."""
COMMITS_BEFORE_KILL = 6
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_sigkilled_writer_loses_at_most_its_open_batch(pool, db_url):
    child = subprocess.Popen(
        [sys.executable, "-m", "tests.storage.writer_child", db_url, "--batch-size", str(BATCH)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        reported = 0
        while reported < COMMITS_BEFORE_KILL:
            line = child.stdout.readline()
            assert line, f"writer exited early: {child.stderr.read()}"
            episode, reported = (int(v) for v in line.split()[1:])
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL

    with pool.engine.connect() as conn:
        if pool.engine.dialect.name == "sqlite":
            assert conn.execute(text("PRAGMA integrity_check")).scalar_one() == "ok"
        rows, max_step = conn.execute(
            text("SELECT count(*), max(step) FROM transitions WHERE episode_id = :e"),
            {"e": episode},
        ).one()
    assert rows % BATCH == 0, f"{rows} rows stored: a partial batch of {rows % BATCH}"
    assert rows >= reported * BATCH and max_step == rows - 1
    assert pool.counts_by_source()["scripted"] == rows  # the episode's counter agrees

    restarted = Pool(db_url, worlds=WORLDS)
    try:
        assert restarted.abort_open_episodes() == 1
        (summary,) = restarted.recent_episodes()
        assert summary["outcome"] == "aborted" and summary["steps"] == rows
        assert sum(len(b) for b in restarted.read_transitions()) == rows
    finally:
        restarted.close()
