"""scripts/run-metrics on a real SQLite pool and a real finished run: the window means of its
metrics and a drive of its last checkpoint (the figures of docs/results/README.md, session 12)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.learner.helpers import finished_ddpg_run

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "run-metrics"


def test_window_means_and_a_drive_of_the_last_checkpoint(tmp_path):
    run_id = finished_ddpg_run(tmp_path, "cluttered")
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path), str(run_id), "--names",
         "q_mean,no_such_metric,own_step_reward", "--drive", "cluttered"],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    q = next(line for line in lines if line.startswith("q_mean"))
    assert q.split()[1] != "-"  # the first window holds the run's rows
    assert (
        next(line for line in lines if line.startswith("no_such_metric")).split()[1:] == ["-"] * 10
    )
    own = next(line for line in lines if line.startswith("own_step_reward")).split()[1:]
    assert own[0] != "-" and own[1:] == ["-"] * 9  # its 80 own steps are in the first window
    drive = next(line for line in lines if line.startswith("step 80:"))
    assert "v mean" in drive and "mean |w|" in drive
