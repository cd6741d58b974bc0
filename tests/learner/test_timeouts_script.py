"""scripts/timeouts on a real SQLite pool and a real finished run: each evaluation mission of
the served checkpoint with its speed figures, and the plot of their paths."""

from __future__ import annotations

from app.storage.pool import Pool
from tests.learner.helpers import finished_ddpg_run, run_script


def test_missions_of_the_served_checkpoint_and_their_plot(tmp_path):
    run_id = finished_ddpg_run(tmp_path, "corridor")
    figure = tmp_path / "paths.png"
    turns = tmp_path / "turns.png"
    done = run_script(
        "timeouts", tmp_path, run_id, "--missions", 2, "--plot", figure, "--turns", turns
    )
    assert done.returncode == 0, done.stderr
    rows = [line.split() for line in done.stdout.splitlines() if line[:1].isdigit()]
    assert [row[0] for row in rows] == ["1000000", "1000001"]
    assert all(row[1] in ("arrived", "timeout", "collided") for row in rows)
    assert all(0.0 <= float(row[5]) <= 1.0 for row in rows)  # mean commanded speed
    assert all(0.0 <= float(row[9]) <= 1.0 for row in rows)  # share of reversed turns
    header = next(line for line in done.stdout.splitlines() if line.startswith("seed"))
    assert header.split()[9] == "flips" and header.split()[11] == "w_copy"
    assert all(-1.5 <= float(row[11]) <= 1.5 for row in rows)  # a slope of a turn in [-1, 1]
    assert figure.stat().st_size > 10_000
    assert turns.stat().st_size > 10_000


def test_the_trace_prints_a_mission_step_by_step_and_refuses_one_not_driven(tmp_path):
    run_id = finished_ddpg_run(tmp_path, "corridor")
    done = run_script("timeouts", tmp_path, run_id, "--missions", 1, "--trace", 0)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("mission 1000000"))
    assert lines[start + 1].split() == ["step", "x", "y", "distance", "heading", "v", "w"]
    first = lines[start + 2].split()
    assert first[0] == "0" and -180 <= float(first[4]) <= 180
    bad = run_script("timeouts", tmp_path, run_id, "--missions", 1, "--trace", 1)
    assert bad.returncode == 2 and "--trace must be a mission from 0 to 0" in bad.stderr


def test_a_run_without_checkpoints_is_a_clear_error(tmp_path):
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    run_id = pool.create_run("corridor", "ddpg", {})
    pool.close()
    done = run_script("timeouts", tmp_path, run_id)
    assert done.returncode == 1
    assert f"run {run_id} has no checkpoint" in done.stderr


def test_step_drives_another_checkpoint_and_refuses_one_the_run_lacks(tmp_path):
    run_id = finished_ddpg_run(tmp_path, "corridor")  # checkpoints at 40 and 80
    done = run_script("timeouts", tmp_path, run_id, "--missions", 1, "--step", 40)
    assert done.returncode == 0, done.stderr
    assert f"run {run_id}, checkpoint at step 40 (corridor)" in done.stdout
    bad = run_script("timeouts", tmp_path, run_id, "--missions", 1, "--step", 50)
    assert bad.returncode == 2
    assert f"--step 50: run {run_id} has checkpoints at 40, 80" in bad.stderr
