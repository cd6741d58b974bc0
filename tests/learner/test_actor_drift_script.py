"""scripts/actor-drift on a real SQLite pool and a real finished run: no drift at the reference
checkpoint, some after it, on the states it says it counted; bad arguments are clear errors."""

from __future__ import annotations

from app.storage.pool import Pool
from tests.learner.helpers import finished_run_with_selection, run_script, store_scripted_episode


def rows(stdout: str) -> dict[int, list[float]]:
    table = [line.split() for line in stdout.splitlines() if line[:1].isdigit()]
    return {int(row[0]): [float(x) for x in row[1:]] for row in table}


def test_drift_is_zero_at_the_reference_and_counted_on_both_kinds_of_state(tmp_path):
    run_id = finished_run_with_selection(tmp_path)
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    store_scripted_episode(pool, seed=1)
    demos = sum(len(b.obs) for b in pool.read_transitions(sources=["scripted"]))
    own = sum(len(b.obs) for b in pool.read_transitions(sources=["agent"], run_id=run_id))
    before = pool.checkpoints(run_id)
    pool.close()
    done = run_script("actor-drift", tmp_path, run_id)
    assert done.returncode == 0, done.stderr
    assert f"demonstrated states: {demos}; the run's own states: {own}" in done.stdout
    got = rows(done.stdout)
    assert list(got) == [c["step"] for c in before] == [40, 80, 120]
    assert got[40] == [0.0, 0.0, 0.0, 0.0]  # the reference against itself
    assert got[120][1] > 0 and got[120][0] > 0  # the actor learnt: it moved on both
    assert abs(got[120][1] - got[120][2] - got[120][3]) < 2e-3  # own = its two components
    later = rows(run_script("actor-drift", tmp_path, run_id, "--from", 80).stdout)
    assert later[80] == [0.0, 0.0, 0.0, 0.0] and later[40][1] > 0


def test_a_missing_run_or_step_is_a_clear_error(tmp_path):
    run_id = finished_run_with_selection(tmp_path)
    bad_step = run_script("actor-drift", tmp_path, run_id, "--from", 50)
    assert bad_step.returncode == 2
    assert f"run {run_id} has no checkpoint at step 50 (it has [40, 80, 120])" in bad_step.stderr
    missing = run_script("actor-drift", tmp_path, run_id + 1)
    assert missing.returncode == 2 and f"run {run_id + 1} has no checkpoint" in missing.stderr
