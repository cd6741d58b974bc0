"""scripts/online-actors on a real SQLite pool and a real finished run that averaged its actor:
the online actors' periodic evaluations beside the averaged ones, and their end of run."""

from __future__ import annotations

from app.storage.pool import Pool
from tests.learner.helpers import finished_run_with_selection, run_script


def test_online_actors_get_the_periodic_missions_and_the_end_of_run_without_touching_the_pool(
    tmp_path,
):
    run_id = finished_run_with_selection(tmp_path, actor_average_tau=0.05)
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    before = pool.checkpoints(run_id)
    done = run_script("online-actors", tmp_path, run_id)
    assert done.returncode == 0, done.stderr
    rows = [line.split() for line in done.stdout.splitlines() if line.strip()[:1].isdigit()]
    assert [row[0] for row in rows] == ["40", "80", "120"]
    for row, checkpoint in zip(rows, before, strict=True):
        got = checkpoint["eval_results"]
        assert row[1] == f"{got['arrivals']}/{got['collisions']}/{got['timeouts']}"
        assert sum(map(int, row[2].split("/"))) == 1  # one mission each (tiny_config)
        assert all(0.0 <= float(d) <= 2.0 for d in row[3:5])  # |dv| |dw|, actions in [-1, 1]
    assert any(float(d) > 0 for row in rows for d in row[3:5])  # the two actors differ
    served = next(line for line in done.stdout.splitlines() if line.startswith("averaged"))
    online = next(line for line in done.stdout.splitlines() if line.startswith("online:"))
    assert f"chooses step {pool.best_checkpoint(run_id=run_id)['step']}" in served
    assert "final evaluation (laser noise on) " in online and online.split()[-1].count("/") == 2
    assert pool.checkpoints(run_id) == before  # the pool is only read
    pool.close()


def test_a_run_that_does_not_average_or_does_not_exist_is_a_clear_error(tmp_path):
    run_id = finished_run_with_selection(tmp_path)
    done = run_script("online-actors", tmp_path, run_id)
    assert done.returncode == 2
    assert f"run {run_id} does not average its actor (actor_average_tau 0)" in done.stderr
    missing = run_script("online-actors", tmp_path, run_id + 1)
    assert missing.returncode == 2
    assert f"run {run_id + 1} has no evaluated checkpoint" in missing.stderr
