"""A separate writer process for the durability and concurrency tests.

``python -m tests.storage.writer_child URL --batch-size B [--batches K] [--threads T]``:
each of T threads opens one scripted episode and appends K batches of B steps (forever when
K is 0), printing ``committed <episode> <n>`` after each commit, then ends its episode.
"""

from __future__ import annotations

import argparse
import sys
import threading

from app.storage.pool import Pool
from tests.storage.conftest import WORLDS
from tests.storage.helpers import make_steps, start

_print_lock = threading.Lock()


def write(pool: Pool, batch_size: int, batches: int, seed: int) -> None:
    episode = start(pool, "scripted", seed=seed)
    done = 0
    while batches == 0 or done < batches:
        pool.append_steps(episode, **make_steps(batch_size, seed=seed * 100_003 + done))
        done += 1
        with _print_lock:
            print(f"committed {episode} {done}", flush=True)
    pool.end_episode(episode, "timeout")


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("url")
    parser.add_argument("--batch-size", type=int, required=True)
    parser.add_argument("--batches", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    pool = Pool(args.url, worlds=WORLDS)
    errors: list[BaseException] = []

    def guarded(seed: int) -> None:
        try:
            write(pool, args.batch_size, args.batches, seed)
        except BaseException as exc:  # reported to the parent through the exit status
            errors.append(exc)

    threads = [threading.Thread(target=guarded, args=(args.seed + i,)) for i in range(args.threads)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    pool.close()
    for exc in errors:
        print(f"writer failed: {exc!r}", file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    raise SystemExit(main())
