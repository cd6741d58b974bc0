"""``navcoach bench store``: how fast the pool takes steps in and hands them to the learner.

On SQLite (a temporary file, WAL) and PostgreSQL (a throwaway schema), with the same random
rows for every variant:
- batched ingest through ``Pool.append_steps`` from numpy arrays (validation, encoding,
  ordering lock, episode counters) against a bare DB-API ``executemany`` of the same rows
  into the same table, from tuples built before the clock starts (one commit per batch);
- tailing through ``Pool.read_transitions`` (decoded to numpy) against a bare chunked
  ``SELECT`` of the same rows that only fetches the driver's tuples.
Variants alternate round by round on the shared, noisy machine, and the best round counts.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from sqlalchemy.exc import OperationalError
from tqdm import tqdm

from app.game.layout import ACT_DIM, LAYOUT_VERSION, OBS_DIM
from app.storage.pool import Pool
from app.storage.scratch import throwaway_schema

BENCH_WORLD = "bench"
BACKENDS = ("sqlite", "postgresql")
DEFAULT_PG_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


@dataclass(frozen=True)
class StoreBenchConfig:
    rows: int = 200_000
    """Transitions written per variant (spread over the rounds)."""
    quick_rows: int = 20_000
    batch: int = 500
    """Steps per ``append_steps`` call: a game session's flush or a learner's episode chunk."""
    batches_per_episode: int = 10
    chunk: int = 50_000
    """Rows per tailing query (the learner's default)."""
    rounds: int = 5
    ingest_target: float = 20_000.0
    tail_target: float = 200_000.0
    """Targets (transitions/s) on SQLite; PostgreSQL has none (it is for sharing, not speed)."""
    seed: int = 0


def configure(parser: argparse.ArgumentParser) -> None:
    defaults = StoreBenchConfig()
    parser.add_argument(
        "--store-rows",
        type=int,
        default=None,
        help=f"transitions per variant (store; default {defaults.rows:,}, --quick {defaults.quick_rows:,})",
    )
    parser.add_argument(
        "--store-batch", type=int, default=defaults.batch, help="steps per append (store)"
    )
    parser.add_argument(
        "--store-rounds",
        type=int,
        default=defaults.rounds,
        help="alternating rounds; the best counts (store)",
    )
    parser.add_argument(
        "--store-backends",
        nargs="+",
        choices=BACKENDS,
        default=list(BACKENDS),
        help="databases to measure (store)",
    )
    parser.add_argument(
        "--store-pg-url", default=DEFAULT_PG_URL,
        help="PostgreSQL server; a throwaway schema is made and dropped (store)",
    )  # fmt: skip


def run_bench(args: argparse.Namespace) -> str:
    base = StoreBenchConfig()
    rows = args.store_rows or (base.quick_rows if args.quick else base.rows)
    config = StoreBenchConfig(rows=rows, batch=args.store_batch, rounds=args.store_rounds)
    data = _random_rows(config)
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    lines: list[str] = []
    skipped: list[str] = []
    written = 0
    for backend in args.store_backends:
        with ExitStack() as stack:
            try:
                url = stack.enter_context(_database(backend, args.store_pg_url))
            except OperationalError as exc:
                skipped.append(
                    f"PostgreSQL skipped: unreachable at {args.store_pg_url} ({exc.orig})"
                )
                continue
            written, rows_out = _measure(backend, url, data, config)
            lines += rows_out
    return _report(config, written, lines, skipped, load)


def _database(backend: str, pg_url: str):
    if backend == "postgresql":
        return throwaway_schema(pg_url, prefix="bench")
    return _sqlite_file()


@contextmanager
def _sqlite_file() -> Iterator[str]:
    with tempfile.TemporaryDirectory(prefix="navcoach-bench-") as folder:
        yield f"sqlite:///{Path(folder) / 'bench.db'}"


@dataclass(frozen=True)
class _Rows:
    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray

    def batch(self, start: int, size: int) -> tuple[np.ndarray, ...]:
        end = start + size
        return (
            self.obs[start:end], self.actions[start:end], self.rewards[start:end],
            self.next_obs[start:end], self.terminated[start:end], self.truncated[start:end],
        )  # fmt: skip


def _random_rows(config: StoreBenchConfig) -> _Rows:
    rng = np.random.default_rng(config.seed)
    n = config.rows
    return _Rows(
        obs=rng.random((n, OBS_DIM), dtype=np.float32),
        actions=rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
        rewards=rng.normal(size=n).astype(np.float32),
        next_obs=rng.random((n, OBS_DIM), dtype=np.float32),
        terminated=np.zeros(n, dtype=bool),
        truncated=np.zeros(n, dtype=bool),
    )


def _measure(
    backend: str, url: str, data: _Rows, config: StoreBenchConfig
) -> tuple[int, list[str]]:
    """(rows written per variant, the two table rows) for one database."""
    pool = Pool(url, worlds=(BENCH_WORLD,))
    try:
        pool.upgrade()
        label = _backend_label(pool)
        per_round = config.rows // config.rounds // config.batch * config.batch
        if per_round == 0:
            raise ValueError(
                f"--store-rows {config.rows} is too small for {config.rounds} rounds of "
                f"batches of {config.batch}"
            )
        ingest = {"pool": 0.0, "bare": 0.0}
        progress = tqdm(
            total=2 * per_round * config.rounds, desc=f"store {backend} ingest",
            unit="row", file=sys.stderr, leave=False,
        )  # fmt: skip
        for r in range(config.rounds):
            start = r * per_round
            elapsed, _ = _timed(_pool_ingest, pool, data, start, per_round, config, progress)
            ingest["pool"] = max(ingest["pool"], per_round / elapsed)
            tuples = _bare_tuples(pool, data, start, per_round, config)
            elapsed, _ = _timed(_bare_ingest, pool, tuples, progress)
            ingest["bare"] = max(ingest["bare"], per_round / elapsed)
        progress.close()
        stored = pool.max_transition_id()
        tail = {"pool": 0.0, "bare": 0.0}
        for _ in range(config.rounds):
            for name, tail_fn in (("pool", _pool_tail), ("bare", _bare_tail)):
                elapsed, count = _timed(tail_fn, pool, config.chunk)
                if count != stored:
                    raise RuntimeError(f"{name} tail read {count} rows, expected {stored}")
                tail[name] = max(tail[name], count / elapsed)
            print(
                f"store {backend} tail: pool {tail['pool']:,.0f}/s, bare {tail['bare']:,.0f}/s",
                file=sys.stderr,
            )
    finally:
        pool.close()
    target = backend == "sqlite"
    return per_round * config.rounds, [
        _row(label, f"batched ingest (batches of {config.batch})", ingest, "bare `executemany`",
             config.ingest_target if target else None),
        _row(label, f"tailing read (chunks of {config.chunk:,})", tail, "bare `SELECT` + fetchall",
             config.tail_target if target else None),
    ]  # fmt: skip


def _timed(fn: Callable, *args) -> tuple[float, object]:
    """(seconds, result) of ``fn(*args)``."""
    started = time.perf_counter()
    result = fn(*args)
    return time.perf_counter() - started, result


def _pool_ingest(
    pool: Pool, data: _Rows, start: int, n: int, config: StoreBenchConfig, progress
) -> None:
    episode = None
    for k, offset in enumerate(range(start, start + n, config.batch)):
        if k % config.batches_per_episode == 0:
            if episode is not None:
                pool.end_episode(episode, "timeout")
            episode = _episode(pool)
        pool.append_steps(episode, *data.batch(offset, config.batch))
        progress.update(config.batch)
    pool.end_episode(episode, "timeout")


def _bare_tuples(pool: Pool, data: _Rows, start: int, n: int, config: StoreBenchConfig):
    """The round's rows as driver tuples, built before the clock starts: the baseline is the
    driver's own insert cost and nothing else."""
    episode = _episode(pool)  # one bare episode per round: steps continue from 0 within it
    batches = []
    for k, offset in enumerate(range(start, start + n, config.batch)):
        obs, actions, rewards, next_obs, terminated, truncated = data.batch(offset, config.batch)
        batches.append([
            (episode, k * config.batch + i, o.tobytes(), a.tobytes(), float(r), no.tobytes(),
             bool(te), bool(tr))
            for i, (o, a, r, no, te, tr) in enumerate(
                zip(obs, actions, rewards, next_obs, terminated, truncated, strict=True)
            )
        ])  # fmt: skip
    return batches


def _bare_ingest(pool: Pool, batches: list[list[tuple]], progress) -> None:
    marker = "?" if pool.engine.dialect.name == "sqlite" else "%s"
    sql = (
        "INSERT INTO transitions (episode_id, step, obs, action, reward, next_obs, terminated, "
        f"truncated) VALUES ({', '.join([marker] * 8)})"
    )
    with pool.engine.connect() as conn:
        raw = conn.connection.driver_connection
        for tuples in batches:
            cursor = raw.cursor()
            if pool.engine.dialect.name == "sqlite":
                cursor.execute("BEGIN IMMEDIATE")
            cursor.executemany(sql, tuples)
            raw.commit()
            cursor.close()
            progress.update(len(tuples))


def _pool_tail(pool: Pool, chunk: int) -> int:
    return sum(len(batch) for batch in pool.read_transitions(0, chunk_size=chunk))


def _bare_tail(pool: Pool, chunk: int) -> int:
    marker = "?" if pool.engine.dialect.name == "sqlite" else "%s"
    sql = (
        "SELECT id, obs, action, reward, next_obs, terminated, truncated FROM transitions "
        f"WHERE id > {marker} ORDER BY id LIMIT {marker}"
    )
    count, watermark = 0, 0
    with pool.engine.connect() as conn:
        cursor = conn.connection.driver_connection.cursor()
        while True:
            cursor.execute(sql, (watermark, chunk))
            rows = cursor.fetchall()
            if not rows:
                break
            count += len(rows)
            watermark = rows[-1][0]
        cursor.close()
    return count


def _episode(pool: Pool) -> int:
    return pool.start_episode(
        "agent", BENCH_WORLD, 0, sim_version="bench", layout_version=LAYOUT_VERSION
    )


def _backend_label(pool: Pool) -> str:
    with pool.engine.connect() as conn:
        if pool.engine.dialect.name == "sqlite":
            version = conn.exec_driver_sql("SELECT sqlite_version()").scalar_one()
            return f"SQLite {version} (file, WAL)"
        version = conn.exec_driver_sql("SHOW server_version").scalar_one()
        return f"PostgreSQL {version.split()[0]} (local, throwaway schema)"


def _row(
    backend: str, what: str, rates: dict[str, float], baseline: str, target: float | None
) -> str:
    met = "—" if target is None else ("yes" if rates["pool"] >= target else "**no**")
    target_text = "none" if target is None else f"≥ {target:,.0f}"
    return (
        f"| {backend} | {what} | {rates['pool']:,.0f} | {baseline} | {rates['bare']:,.0f} | "
        f"{rates['pool'] / rates['bare']:.2f} | {target_text} | {met} |"
    )


def _report(
    config: StoreBenchConfig, written: int, lines: list[str], skipped: list[str], load: str
) -> str:
    head = (
        f"Transition pool, in transitions/s: {written:,} random transitions per variant "
        f"(obs and next obs 28 float32, action 2 float32, reward, two flags), best of "
        f"{config.rounds} alternating rounds (load average at the start: {load}). The pool API "
        "and its baseline ran on the same rows in the same run; the ratio is what the API's "
        "validation, encoding, ordering and decoding cost. Ingest baseline: DB-API "
        "`executemany` of tuples built before timing, one commit per batch. Tail baseline: "
        "DB-API `SELECT` of the same rows in the same chunks, tuples fetched, not decoded.\n\n"
        "| database | figure | pool API | baseline | baseline | pool / baseline | target | met |\n"
        "|---|---|---:|---|---:|---:|---|---|\n"
    )
    return head + "\n".join(lines) + "".join(f"\n\n{s}" for s in skipped) + "\n"
