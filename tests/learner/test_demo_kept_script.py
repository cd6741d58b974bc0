"""scripts/demo-kept on a real SQLite pool: per outcome, the demonstrations a quality minimum
keeps (the counts of docs/results/README.md, session 37), and a missing pool refused."""

from __future__ import annotations

from app.storage.pool import Pool
from tests.learner.helpers import run_script
from tests.storage.helpers import make_steps, start


def _pool_with_episodes(tmp_path) -> None:
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    try:
        for outcome, n in (("arrived", 30), ("timeout", 20), (None, 7)):
            episode = start(pool)
            pool.append_steps(episode, **make_steps(n, terminal=outcome == "arrived"))
            if outcome:
                pool.end_episode(episode, outcome)
    finally:
        pool.close()


def _rows(stdout: str) -> dict[str, list[str]]:
    rows = [line.strip("|").split("|") for line in stdout.splitlines()[2:]]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows}


def test_counts_per_outcome_and_what_the_minimum_keeps(tmp_path):
    _pool_with_episodes(tmp_path)
    every = run_script("demo-kept", tmp_path, "--min", "0")
    assert every.returncode == 0, every.stderr
    rows = _rows(every.stdout)
    assert rows["arrived"] == ["1", "30", "1", "30"]
    assert rows["timeout"] == ["1", "20", "1", "20"]
    assert rows["open"] == ["1", "7", "0", "0"]  # no score yet: not sampled
    assert rows["all"] == ["3", "57", "2", "50"]
    none = _rows(run_script("demo-kept", tmp_path, "--min", "2").stdout)  # scores are in [0, 1]
    assert none["all"] == ["3", "57", "0", "0"]


def test_a_missing_pool_is_a_clear_error(tmp_path):
    done = run_script("demo-kept", tmp_path / "nowhere")
    assert done.returncode != 0 and "no pool there" in done.stderr
