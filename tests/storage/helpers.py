"""Small factories for storage tests: random but valid steps, and an episode to put them in."""

from __future__ import annotations

import subprocess
import sys
from contextlib import contextmanager

import numpy as np

from app.game.layout import ACT_DIM, LAYOUT_VERSION, OBS_DIM

SIM_VERSION = "test-sim"


def make_steps(n: int, seed: int = 0, *, terminal: bool = False) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    terminated = np.zeros(n, dtype=bool)
    if terminal and n:
        terminated[-1] = True
    return {
        "obs": rng.random((n, OBS_DIM), dtype=np.float32),
        "actions": rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "next_obs": rng.random((n, OBS_DIM), dtype=np.float32),
        "terminated": terminated,
        "truncated": np.zeros(n, dtype=bool),
    }


def start(pool, source: str = "scripted", world: str = "cluttered", **kwargs) -> int:
    return pool.start_episode(
        source,
        world,
        kwargs.pop("seed", 1),
        sim_version=SIM_VERSION,
        layout_version=LAYOUT_VERSION,
        **kwargs,
    )


HOLD_LOCK = """
import sqlite3, sys
conn = sqlite3.connect(sys.argv[1], isolation_level=None)
conn.execute("BEGIN IMMEDIATE")
print("locked", flush=True)
sys.stdin.readline()
conn.execute("ROLLBACK")
"""


@contextmanager
def sqlite_write_lock(path):
    """Another process holds the SQLite file's write lock until the block ends."""
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(path)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        yield
    finally:
        holder.communicate("\n", timeout=10)
