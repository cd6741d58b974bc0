"""scripts/selection-study on a real SQLite pool and a real finished run: it replays the run's
own selection round exactly, compares the other rules, caches its missions and refuses bad
input."""

from __future__ import annotations

import json
import re

from app.storage.pool import Pool
from tests.learner.helpers import finished_run_with_selection, run_script


def table(stdout: str) -> list[str]:
    """The report's table (pybullet prints ``argv[0]=`` lines of its own to stdout)."""
    return [line for line in stdout.splitlines() if line.startswith("|")]


def score(cell: str) -> float:
    arrivals, collisions = map(int, re.fullmatch(r"\d+: (\d+)/(\d+)", cell).groups())
    return arrivals - 5 * collisions


def test_it_replays_the_runs_own_round_and_ranks_the_oracle_highest(tmp_path):
    run_id = finished_run_with_selection(tmp_path)
    done = run_script(
        "selection-study", tmp_path, "--candidates", 3, "--missions", 3, "--oracle", "--jobs", 1
    )
    assert done.returncode == 0, done.stderr  # 2 would mean the replay served another checkpoint
    lines = done.stdout.splitlines()
    header = next(line for line in lines if line.startswith("| run |"))
    names = [c.strip() for c in header.strip("|").split("|")][1:]
    assert names == ["periodic", "top2x2", "top2x3", "top3x2", "top3x3", "oracle"]
    row = next(line for line in lines if line.startswith(f"| {tmp_path.name} run {run_id} "))
    cells = [c.strip() for c in row.strip("|").split("|")][1:]
    assert len(cells) == len(names)
    assert all(score(cells[-1]) >= score(c) for c in cells)  # no rule beats the best final
    assert "(the runs used top2x2)" in done.stdout
    assert re.search(r"^\| sums \| \d+/\d+; [01] of 1 on target \|", done.stdout, re.M)
    cache = json.loads((tmp_path / "selection-study.json").read_text())
    assert len(cache) == 3 and all(len(e["selection"]) == 3 for e in cache.values())
    served = [e for e in cache.values() if "final" not in e]
    assert len(served) == 1  # the served checkpoint's final is the run's own
    assert all(len(e["final"]) == 2 for e in cache.values() if "final" in e)
    again = run_script(
        "selection-study", tmp_path, "--candidates", 3, "--missions", 3, "--oracle", "--jobs", 1
    )
    assert again.returncode == 0, again.stderr
    assert again.stderr.count(": 0 evaluations to run") == 2  # selection, final: all cached
    assert table(again.stdout) == table(done.stdout)
    plain = run_script("selection-study", tmp_path, "--candidates", 3, "--missions", 3, "--jobs", 1)
    assert plain.returncode == 0 and "| oracle |" not in plain.stdout
    assert table(plain.stdout)[2:] == [
        line.rsplit(" | ", 1)[0] + " |" for line in table(done.stdout)[2:]
    ]  # the same rows, without the oracle's column


def test_bad_input_is_a_clear_error(tmp_path):
    missing = run_script("selection-study", tmp_path)
    assert missing.returncode == 2 and "no navcoach.db there" in missing.stderr
    small = run_script("selection-study", tmp_path, "--candidates", 1)
    assert small.returncode == 2 and "--candidates must be >= 2" in small.stderr
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    pool.create_run("cluttered", "ddpg", {})  # never trained: nothing to study
    pool.close()
    empty = run_script("selection-study", tmp_path)
    assert empty.returncode == 1
    assert "no finished run with a selection round and a final evaluation" in empty.stdout
