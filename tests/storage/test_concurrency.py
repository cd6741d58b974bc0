"""30 writers appending at once while a reader tails the pool: no "database is locked", no
lost or duplicated rows, and the tail never sees an id below its watermark appear late."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from tests.storage.helpers import make_steps, start

WRITERS = 30
BATCHES = 8
BATCH = 25
PROCESSES = 5
"""For the multi-process variant: PROCESSES processes of WRITERS // PROCESSES threads."""
ROOT = Path(__file__).resolve().parents[2]


class Tail(threading.Thread):
    """Tails the pool by watermark until told to stop, then drains what is left."""

    def __init__(self, pool) -> None:
        super().__init__()
        self.pool = pool
        self.stop = threading.Event()
        self.ids: list[np.ndarray] = []
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            watermark = 0
            while True:
                stopping = self.stop.is_set()
                for batch in self.pool.read_transitions(watermark, chunk_size=100):
                    self.ids.append(batch.ids)
                    watermark = int(batch.ids[-1])
                if stopping:
                    return
                self.stop.wait(0.01)
        except BaseException as exc:
            self.error = exc

    def all_ids(self) -> np.ndarray:
        return np.concatenate(self.ids) if self.ids else np.zeros(0, dtype=np.int64)


def _check(pool, tail: Tail, expected: int) -> None:
    assert tail.error is None, repr(tail.error)
    ids = tail.all_ids()
    assert len(ids) == expected and np.all(np.diff(ids) > 0)
    everything = np.concatenate([b.ids for b in pool.read_transitions()])
    np.testing.assert_array_equal(ids, everything)  # the tail missed nothing
    assert pool.counts_by_source()["scripted"] == expected
    episodes = pool.recent_episodes(limit=WRITERS + 1)
    assert len(episodes) == WRITERS
    assert all(e["steps"] == BATCHES * BATCH and e["outcome"] == "timeout" for e in episodes)


def test_thirty_writer_threads_and_a_tailing_reader(pool):
    errors: list[BaseException] = []
    go = threading.Barrier(WRITERS)

    def writer(seed: int) -> None:
        try:
            episode = start(pool, "scripted", seed=seed)
            go.wait()
            for k in range(BATCHES):
                pool.append_steps(episode, **make_steps(BATCH, seed=seed * 1000 + k))
            pool.end_episode(episode, "timeout")
        except BaseException as exc:
            errors.append(exc)

    tail = Tail(pool)
    tail.start()
    threads = [threading.Thread(target=writer, args=(i,)) for i in range(WRITERS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    tail.stop.set()
    tail.join()
    assert errors == []
    _check(pool, tail, WRITERS * BATCHES * BATCH)


@pytest.mark.slow
def test_thirty_writers_in_five_processes_and_a_tailing_reader(pool, db_url):
    tail = Tail(pool)
    tail.start()
    children = [
        subprocess.Popen(
            [
                sys.executable, "-m", "tests.storage.writer_child", db_url,
                "--batch-size", str(BATCH), "--batches", str(BATCHES),
                "--threads", str(WRITERS // PROCESSES), "--seed", str(p * 100),
            ],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )
        for p in range(PROCESSES)
    ]  # fmt: skip
    outputs = [(child.communicate(timeout=300)[1], child.returncode) for child in children]
    tail.stop.set()
    tail.join()
    assert [err for err, rc in outputs if rc != 0] == []  # "database is locked" would show here
    _check(pool, tail, WRITERS * BATCHES * BATCH)


def test_a_slow_writer_never_lets_the_tail_skip_its_rows(pool, monkeypatch):
    """A transaction that got its ids first but commits late must not be passed by the tail.

    The first writer is held inside its transaction (after its insert, at the clock read);
    a second writer must not commit higher ids meanwhile, or a reader would move its
    watermark past the first writer's rows and never see them.
    """
    import app.storage.pool as pool_module

    slow_episode, fast_episode = start(pool), start(pool)
    inside, release = threading.Event(), threading.Event()
    real_now = pool_module.now

    def held_now():
        if threading.current_thread().name == "slow":
            inside.set()
            release.wait(10)
        return real_now()

    monkeypatch.setattr(pool_module, "now", held_now)
    slow = threading.Thread(
        target=pool.append_steps, args=(slow_episode, *make_steps(BATCH).values()), name="slow"
    )
    fast = threading.Thread(
        target=pool.append_steps, args=(fast_episode, *make_steps(BATCH, seed=1).values())
    )
    slow.start()
    assert inside.wait(10)
    fast.start()
    fast.join(0.5)  # give it time to commit, if it (wrongly) could
    seen = [int(i) for b in pool.read_transitions() for i in b.ids]
    release.set()
    slow.join(10)
    fast.join(10)
    later = [int(i) for b in pool.read_transitions(seen[-1] if seen else 0) for i in b.ids]
    assert len(seen) + len(later) == 2 * BATCH
