"""scripts/collision-starts on a real SQLite pool and a real finished run: every final-evaluation
mission of the served checkpoint lands in one start-clearance band, with its collisions, and bad
input is a clear error."""

from __future__ import annotations

import re

from app.storage.checkpoint_ranking import final_result
from app.storage.pool import Pool
from tests.learner.helpers import finished_run_with_selection, run_script


def test_each_final_mission_is_counted_once_in_its_start_band(tmp_path):
    run_id = finished_run_with_selection(tmp_path)
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    result = final_result(pool.best_checkpoint(run_id=run_id))
    pool.close()
    done = run_script("collision-starts", tmp_path, "--bands", "0.9,1.2")
    assert done.returncode == 0, done.stderr
    rows = [
        re.fullmatch(r"\| ([\d.]+) to ([\d.inf]+) \| (\d+) \| (\d+) \| .* \| .* \|", line)
        for line in done.stdout.splitlines()
        if re.match(r"\| [\d.]+ to ", line)
    ]
    assert [(r[1], r[2]) for r in rows] == [("0", "0.9"), ("0.9", "1.2"), ("1.2", "inf")]
    assert sum(int(r[3]) for r in rows) == result["missions"]  # the final evaluation's, each once
    assert sum(int(r[4]) for r in rows) == len(result["collided_missions"])
    assert f"{result['collisions']} collisions" in done.stdout


def test_bad_input_is_a_clear_error(tmp_path):
    missing = run_script("collision-starts", tmp_path)
    assert missing.returncode == 2 and "no navcoach.db there" in missing.stderr
    for bands, message in (("a,b", "must be numbers"), ("1.2,0.9", "positive and ascending")):
        bad = run_script("collision-starts", tmp_path, "--bands", bands)
        assert bad.returncode == 2 and message in bad.stderr
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    pool.create_run("cluttered", "ddpg", {})  # never trained: no final evaluation
    pool.close()
    empty = run_script("collision-starts", tmp_path)
    assert empty.returncode == 1 and "no finished run with a final evaluation" in empty.stdout
