"""The transition pool: the small API through which the game, the learner and the dashboard
reach the database, so that no SQL leaks out of ``app/storage``.

One ``Pool`` per process, shared by its threads: every method opens its own connection, and
every write is one transaction that either lands whole or not at all (bad input is refused
with ``PoolError`` before anything is written). The learner tails the pool by transition id:
ids only grow and, because of how writes are ordered (see ``engine.py``), a row never becomes
visible below a watermark a reader has already passed.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Connection, Integer, LargeBinary, case, cast, func, insert, select, update
from sqlalchemy.exc import SQLAlchemyError

from app.game.layout import ACT_DIM, OBS_DIM
from app.storage import migrate, validation
from app.storage.engine import EngineConfig, Writer, make_engine
from app.storage.models import (
    DEMO_SOURCES,
    OUTCOMES,
    RUN_STATUSES,
    SOURCES,
    CheckpointRow,
    EpisodeRow,
    MetricRow,
    PlayerRow,
    RunRow,
    TransitionRow,
)
from app.storage.records import (
    EpisodeSummary,
    LeaderboardRow,
    Player,
    PoolError,
    TransitionBatch,
)

__all__ = ["Pool", "PoolError", "Player", "EpisodeSummary", "TransitionBatch", "LeaderboardRow"]

PLAYERS = PlayerRow.__table__
EPISODES = EpisodeRow.__table__
TRANSITIONS = TransitionRow.__table__
RUNS = RunRow.__table__
CHECKPOINTS = CheckpointRow.__table__
METRICS = MetricRow.__table__

RANKED_OUTCOMES = ("arrived", "collided", "timeout")
"""Outcomes that count on the leaderboard; an aborted episode is not a finished game."""


@dataclass(frozen=True)
class PoolConfig:
    engine: EngineConfig = EngineConfig()
    token_bytes: int = 32
    """Entropy of a player's secret token."""
    last_seen_resolution_s: float = 60.0
    """``player_by_token`` writes last_seen at most this often, so a look-up is usually a read."""
    default_chunk_size: int = 50_000


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def _utc(value: dt.datetime | None) -> dt.datetime | None:
    """SQLite hands back naive datetimes; everything stored is UTC."""
    if value is None or value.tzinfo is not None:
        return value
    return value.replace(tzinfo=dt.UTC)


def _iso(value: dt.datetime | None) -> str | None:
    value = _utc(value)
    return None if value is None else value.isoformat()


def _hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def _max_len(column) -> int:
    return column.type.length


class Pool:
    """The pool on one database URL (see ``app.settings``: ``NAVCOACH_DATABASE_URL``).

    :param url: any SQLAlchemy URL; a SQLite file (the default) or PostgreSQL to share hosts.
    :param worlds: world names episodes and runs may name; by default ``list_worlds()``.
    """

    def __init__(
        self, url: str, worlds: Iterable[str] | None = None, config: PoolConfig | None = None
    ) -> None:
        self.url = url
        self.config = config or PoolConfig()
        self.engine = make_engine(url, self.config.engine)
        self._writer = Writer(self.engine, self.config.engine)
        self._worlds = None if worlds is None else frozenset(worlds)

    @classmethod
    def from_url(cls, url: str, worlds: Iterable[str] | None = None) -> Pool:
        return cls(url, worlds)

    # -- lifecycle ---------------------------------------------------------------------------

    def upgrade(self) -> str:
        """Migrate the schema to the newest revision (Alembic); returns that revision."""
        return migrate.upgrade(self.engine)

    def close(self) -> None:
        self.engine.dispose()

    def ping(self) -> bool:
        try:
            with self.engine.connect() as conn:
                conn.execute(select(1))
        except SQLAlchemyError:
            return False
        return True

    def known_worlds(self) -> frozenset[str]:
        if self._worlds is None:
            from app.game.worlds import list_worlds

            self._worlds = frozenset(list_worlds())
        return self._worlds

    def _world(self, world: object) -> str:
        return validation.choice("world", world, self.known_worlds())

    # -- players -----------------------------------------------------------------------------

    def create_player(self, name: str) -> Player:
        """A new player; the returned token is the only copy of the secret (only a hash is kept)."""
        name = validation.player_name(name)
        token = secrets.token_urlsafe(self.config.token_bytes)
        now = _now()
        with self._writer.begin() as conn:
            player_id = conn.execute(
                insert(PLAYERS).values(
                    name=name, token_hash=_hash_token(token), created_at=now, last_seen_at=now
                )
            ).inserted_primary_key[0]
        return Player(id=player_id, name=name, token=token, created_at=now, last_seen_at=now)

    def player_by_token(self, token: str) -> Player | None:
        """The player holding ``token`` (last_seen refreshed), or None for an unknown token."""
        if not isinstance(token, str) or not token:
            return None
        where = PLAYERS.c.token_hash == _hash_token(token)
        with self.engine.connect() as conn:
            row = conn.execute(select(PLAYERS).where(where)).one_or_none()
        if row is None:
            return None
        now = _now()
        if (now - _utc(row.last_seen_at)).total_seconds() < self.config.last_seen_resolution_s:
            return _player(row)
        with self._writer.begin() as conn:
            conn.execute(update(PLAYERS).where(where).values(last_seen_at=now))
        return _player(row, last_seen_at=now)

    def get_player(self, player_id: int) -> Player | None:
        with self.engine.connect() as conn:
            row = conn.execute(select(PLAYERS).where(PLAYERS.c.id == player_id)).one_or_none()
        return None if row is None else _player(row)

    def count_players(self) -> int:
        with self.engine.connect() as conn:
            return conn.execute(select(func.count()).select_from(PLAYERS)).scalar_one()

    # -- episodes ----------------------------------------------------------------------------

    def start_episode(
        self,
        source: str,
        world: str,
        seed: int | None,
        *,
        player_id: int | None = None,
        run_id: int | None = None,
        sim_version: str,
        layout_version: str,
        meta: dict | None = None,
    ) -> int:
        """Open an episode; store its steps with ``append_steps``, close it with ``end_episode``.

        ``sim_version`` and ``layout_version`` are kept so the episode can be replayed or
        re-scored later. A ``human`` episode needs the player who plays it.
        """
        source = validation.choice("source", source, SOURCES)
        values = {
            "source": source,
            "world": self._world(world),
            "seed": validation.optional_int("seed", seed),
            "player_id": validation.optional_int("player_id", player_id, minimum=1),
            "run_id": validation.optional_int("run_id", run_id, minimum=1),
            "sim_version": validation.text(
                "sim_version", sim_version, max_len=_max_len(EPISODES.c.sim_version)
            ),
            "layout_version": validation.text(
                "layout_version", layout_version, max_len=_max_len(EPISODES.c.layout_version)
            ),
            "meta": validation.json_object("meta", meta),
            "outcome": None,
            "total_return": 0.0,
            "steps": 0,
            "started_at": _now(),
        }
        if source == "human" and player_id is None:
            raise PoolError("a human episode needs player_id")
        with self._writer.begin() as conn:
            if player_id is not None:
                _require(conn, PLAYERS, player_id, "player_id")
            if run_id is not None:
                _require(conn, RUNS, run_id, "run_id")
            return conn.execute(insert(EPISODES).values(**values)).inserted_primary_key[0]

    def append_steps(
        self, episode_id: int, obs, actions, rewards, next_obs, terminated, truncated
    ) -> int:
        """Store N steps of an open episode in one transaction; returns N.

        Shapes: obs and next_obs (N, OBS_DIM), actions (N, ACT_DIM), the rest (N,). Step
        indices continue from the episode's last stored step. Refused whole (``PoolError``)
        on a bad shape, NaN or infinity, a terminal step that is not the last, or an episode
        that is unknown, ended, or already past its terminal step.
        """
        batch = validation.steps(obs, actions, rewards, next_obs, terminated, truncated)
        n = len(batch)
        with self._writer.begin(ordered=True) as conn:
            first_step = _open_episode(conn, episode_id)["steps"]
            if first_step > 0 and n:
                _refuse_after_terminal(conn, episode_id, first_step - 1)
            if not n:
                return 0
            obs_b = batch.obs.tobytes()
            next_b = batch.next_obs.tobytes()
            act_b = batch.actions.tobytes()
            o, a = OBS_DIM * 4, ACT_DIM * 4
            rows = [
                {
                    "episode_id": episode_id,
                    "step": first_step + i,
                    "obs": obs_b[i * o : (i + 1) * o],
                    "action": act_b[i * a : (i + 1) * a],
                    "reward": reward,
                    "next_obs": next_b[i * o : (i + 1) * o],
                    "terminated": term,
                    "truncated": trunc,
                }
                for i, (reward, term, trunc) in enumerate(
                    zip(
                        batch.rewards.tolist(),
                        batch.terminated.tolist(),
                        batch.truncated.tolist(),
                        strict=True,
                    )
                )
            ]
            conn.execute(insert(TRANSITIONS), rows)
            conn.execute(
                update(EPISODES)
                .where(EPISODES.c.id == episode_id)
                .values(
                    steps=EPISODES.c.steps + n,
                    total_return=EPISODES.c.total_return
                    + float(batch.rewards.astype(np.float64).sum()),
                    last_step_at=_now(),
                )
            )
        return n

    def end_episode(self, episode_id: int, outcome: str) -> EpisodeSummary:
        """Close an open episode; its return and steps are those of its stored steps."""
        outcome = validation.choice("outcome", outcome, OUTCOMES)
        now = _now()
        with self._writer.begin() as conn:
            row = _open_episode(conn, episode_id)
            conn.execute(
                update(EPISODES)
                .where(EPISODES.c.id == episode_id)
                .values(outcome=outcome, ended_at=now)
            )
        return EpisodeSummary(
            id=episode_id,
            source=row["source"],
            world=row["world"],
            outcome=outcome,
            return_=float(row["total_return"]),
            steps=int(row["steps"]),
            player_id=row["player_id"],
            run_id=row["run_id"],
            started_at=_utc(row["started_at"]),
            ended_at=now,
        )

    def abort_open_episodes(self, idle_for_s: float | None = None) -> int:
        """Mark episodes left open (by a process that died) as ``aborted``; returns how many.

        With one server on a SQLite file every open episode at start-up is a leftover. Where
        several servers share a PostgreSQL pool, pass ``idle_for_s`` so that only episodes
        without a step for that long are closed, not a live game on another host.
        """
        now = _now()
        stmt = update(EPISODES).where(EPISODES.c.outcome.is_(None))
        if idle_for_s is not None:
            cutoff = now - dt.timedelta(seconds=validation.finite("idle_for_s", idle_for_s))
            last = func.coalesce(EPISODES.c.last_step_at, EPISODES.c.started_at)
            stmt = stmt.where(last < cutoff)
        with self._writer.begin() as conn:
            return conn.execute(stmt.values(outcome="aborted", ended_at=now)).rowcount

    # -- tailing -----------------------------------------------------------------------------

    def read_transitions(
        self,
        after_id: int = 0,
        *,
        sources: Iterable[str] | None = None,
        world: str | None = None,
        run_id: int | None = None,
        chunk_size: int | None = None,
    ) -> Iterator[TransitionBatch]:
        """Every transition with id above ``after_id``, in id order, in chunks of arrays;
        optionally only those of some sources, of one world, or of one training run's episodes.

        The learner keeps ``batch.ids[-1]`` as its watermark and calls again later for what
        arrived since. Each chunk is one query, so memory stays bounded by ``chunk_size``.
        """
        after_id = validation.integer("after_id", after_id)
        chunk_size = validation.integer(
            "chunk_size", chunk_size or self.config.default_chunk_size, minimum=1
        )
        query = select(
            TRANSITIONS.c.id,
            TRANSITIONS.c.episode_id,
            TRANSITIONS.c.reward,
            # One blob and one int per row instead of three blobs and two booleans: fewer
            # Python objects per row is most of what a chunk costs to fetch and decode.
            cast(
                TRANSITIONS.c.obs.concat(TRANSITIONS.c.action).concat(TRANSITIONS.c.next_obs),
                LargeBinary,
            ),
            cast(TRANSITIONS.c.terminated, Integer) + 2 * cast(TRANSITIONS.c.truncated, Integer),
        )
        chosen = []
        if sources is not None:
            wanted = [validation.choice("sources", s, SOURCES) for s in sources]
            chosen.append(EPISODES.c.source.in_(wanted))
        if world is not None:
            chosen.append(EPISODES.c.world == self._world(world))
        if run_id is not None:
            chosen.append(EPISODES.c.run_id == validation.integer("run_id", run_id, minimum=1))
        if chosen:
            query = query.where(TRANSITIONS.c.episode_id.in_(select(EPISODES.c.id).where(*chosen)))
        query = query.order_by(TRANSITIONS.c.id).limit(chunk_size)
        watermark = after_id
        while True:
            with self.engine.connect() as conn:
                rows = _fetch_raw(conn, query.where(TRANSITIONS.c.id > watermark))
                if not rows:
                    return
                batch = _decode(rows, _sources_of(conn, rows))
            yield batch
            if len(rows) < chunk_size:
                return
            watermark = int(batch.ids[-1])

    def max_transition_id(self) -> int:
        with self.engine.connect() as conn:
            return conn.execute(select(func.max(TRANSITIONS.c.id))).scalar_one() or 0

    # -- statistics --------------------------------------------------------------------------

    def counts_by_source(self, world: str | None = None) -> dict[str, int]:
        """Stored transitions per source (every source present, zeros included)."""
        return self._per_source(func.sum(EPISODES.c.steps), world)

    def episode_counts(self, world: str | None = None) -> dict[str, int]:
        """Episodes per source, open ones included."""
        return self._per_source(func.count(), world)

    def _per_source(self, aggregate, world: str | None) -> dict[str, int]:
        query = select(EPISODES.c.source, aggregate).group_by(EPISODES.c.source)
        if world is not None:
            query = query.where(EPISODES.c.world == self._world(world))
        counts = dict.fromkeys(SOURCES, 0)
        with self.engine.connect() as conn:
            for source, value in conn.execute(query):
                counts[source] = int(value or 0)
        return counts

    def get_episode(self, episode_id: int) -> dict | None:
        """One episode's record (as in ``recent_episodes``), or None when unknown."""
        found = self._episodes(EPISODES.c.id == episode_id, 1)
        return found[0] if found else None

    def recent_episodes(self, limit: int = 20) -> list[dict]:
        limit = validation.integer("limit", limit, minimum=1)
        return self._episodes(None, limit)

    def player_history(self, player_id: int, limit: int = 50) -> list[dict]:
        """A player's episodes, newest first."""
        limit = validation.integer("limit", limit, minimum=1)
        return self._episodes(EPISODES.c.player_id == player_id, limit)

    def _episodes(self, where, limit: int) -> list[dict]:
        query = (
            select(EPISODES, PLAYERS.c.name.label("player_name"))
            .outerjoin(PLAYERS, PLAYERS.c.id == EPISODES.c.player_id)
            .order_by(EPISODES.c.id.desc())
            .limit(limit)
        )
        if where is not None:
            query = query.where(where)
        with self.engine.connect() as conn:
            return [_episode_dict(row) for row in conn.execute(query).mappings()]

    def leaderboard(self, world: str, limit: int = 50) -> list[LeaderboardRow]:
        """Best return per player in ``world`` (human episodes; fewer steps wins a tie)."""
        world = self._world(world)
        limit = validation.integer("limit", limit, minimum=1)
        mine = EPISODES.c.player_id
        best_first = (
            EPISODES.c.total_return.desc(),
            EPISODES.c.steps.asc(),
            EPISODES.c.id.asc(),
        )
        ranked = (
            select(
                EPISODES.c.id,
                mine.label("player_id"),
                EPISODES.c.total_return,
                EPISODES.c.steps,
                func.row_number().over(partition_by=mine, order_by=best_first).label("nth"),
                func.count().over(partition_by=mine).label("episodes"),
                func.sum(case((EPISODES.c.outcome == "arrived", 1), else_=0))
                .over(partition_by=mine)
                .label("goals"),
            )
            .where(
                EPISODES.c.source == "human",
                EPISODES.c.world == world,
                EPISODES.c.outcome.in_(RANKED_OUTCOMES),
                mine.is_not(None),
            )
            .subquery()
        )
        query = (
            select(ranked, PLAYERS.c.name)
            .join(PLAYERS, PLAYERS.c.id == ranked.c.player_id)
            .where(ranked.c.nth == 1)
            .order_by(ranked.c.total_return.desc(), ranked.c.steps.asc(), ranked.c.id.asc())
            .limit(limit)
        )
        with self.engine.connect() as conn:
            rows = conn.execute(query).all()
        return [
            LeaderboardRow(
                rank=rank,
                player_id=row.player_id,
                name=row.name,
                best_return=float(row.total_return),
                steps=int(row.steps),
                goals=int(row.goals),
                episodes=int(row.episodes),
            )
            for rank, row in enumerate(rows, start=1)
        ]

    def player_stats(self, player_id: int) -> dict:
        """A player's totals overall and per world (finished episodes; aborted ones apart)."""
        player = self.get_player(player_id)
        if player is None:
            raise PoolError(f"player_id {player_id} does not exist")
        finished = EPISODES.c.outcome.in_(RANKED_OUTCOMES)
        query = (
            select(
                EPISODES.c.world,
                func.count().label("episodes"),
                func.sum(case((EPISODES.c.outcome == "arrived", 1), else_=0)).label("goals"),
                func.sum(case((EPISODES.c.outcome == "aborted", 1), else_=0)).label("aborted"),
                func.sum(EPISODES.c.steps).label("steps"),
                func.max(case((finished, EPISODES.c.total_return))).label("best_return"),
            )
            .where(EPISODES.c.player_id == player_id, EPISODES.c.outcome.is_not(None))
            .group_by(EPISODES.c.world)
        )
        with self.engine.connect() as conn:
            rows = conn.execute(query).all()
        worlds = {
            row.world: {
                "episodes": int(row.episodes - row.aborted),
                "aborted": int(row.aborted),
                "goals": int(row.goals),
                "steps": int(row.steps or 0),
                "best_return": None if row.best_return is None else float(row.best_return),
            }
            for row in rows
        }
        return {
            "player_id": player.id,
            "name": player.name,
            "created_at": _iso(player.created_at),
            "last_seen_at": _iso(player.last_seen_at),
            "episodes": sum(w["episodes"] for w in worlds.values()),
            "aborted": sum(w["aborted"] for w in worlds.values()),
            "goals": sum(w["goals"] for w in worlds.values()),
            "steps": sum(w["steps"] for w in worlds.values()),
            "worlds": worlds,
        }

    # -- training runs -----------------------------------------------------------------------

    def create_run(self, world: str, preset: str, config: dict) -> int:
        now = _now()
        values = {
            "world": self._world(world),
            "preset": validation.text("preset", preset, max_len=_max_len(RUNS.c.preset)),
            "config": validation.json_object("config", config, optional=False),
            "status": "starting",
            "step": 0,
            "created_at": now,
            "heartbeat_at": now,
        }
        with self._writer.begin() as conn:
            return conn.execute(insert(RUNS).values(**values)).inserted_primary_key[0]

    def heartbeat(
        self,
        run_id: int,
        status: str | None = None,
        *,
        step: int | None = None,
        message: str | None = None,
        pid: int | None = None,
    ) -> None:
        """Say a run is alive (and optionally its status, step, message, pid).

        A message longer than the column is cut (with an ellipsis) rather than refused: it is
        often an exception text, and losing the heartbeat over its length would be worse.
        """
        values: dict = {"heartbeat_at": _now()}
        if status is not None:
            values["status"] = validation.choice("status", status, RUN_STATUSES)
        if step is not None:
            values["step"] = validation.integer("step", step)
        if pid is not None:
            values["pid"] = validation.integer("pid", pid, minimum=1)
        if message is not None:
            limit = _max_len(RUNS.c.message)
            text = str(message)
            values["message"] = text if len(text) <= limit else text[: limit - 1] + "…"
        with self._writer.begin() as conn:
            _require(conn, RUNS, run_id, "run_id")
            conn.execute(update(RUNS).where(RUNS.c.id == run_id).values(**values))

    def get_run(self, run_id: int) -> dict | None:
        runs = self._runs(RUNS.c.id == run_id)
        return runs[0] if runs else None

    def list_runs(self) -> list[dict]:
        """All runs, newest first."""
        return self._runs(None)

    def _runs(self, where) -> list[dict]:
        query = select(RUNS).order_by(RUNS.c.id.desc())
        if where is not None:
            query = query.where(where)
        now = _now()
        with self.engine.connect() as conn:
            rows = conn.execute(query).mappings().all()
        return [
            {
                **{k: row[k] for k in ("id", "world", "preset", "config", "status", "step")},
                "message": row["message"],
                "pid": row["pid"],
                "created_at": _iso(row["created_at"]),
                "heartbeat_at": _iso(row["heartbeat_at"]),
                "heartbeat_age_s": (now - _utc(row["heartbeat_at"])).total_seconds(),
            }
            for row in rows
        ]

    def add_metrics(self, run_id: int, step: int, values: dict[str, float]) -> None:
        """Record named scalars of a run at ``step`` (each finite; names up to 64 chars)."""
        step = validation.integer("step", step)
        if not isinstance(values, dict):
            raise PoolError(f"values must be a dict of name -> number, got {type(values).__name__}")
        rows = [
            {
                "run_id": run_id,
                "step": step,
                "name": validation.text("metric name", name, max_len=_max_len(METRICS.c.name)),
                "value": validation.finite(f"metric {name!r}", value),
            }
            for name, value in values.items()
        ]
        with self._writer.begin() as conn:
            _require(conn, RUNS, run_id, "run_id")
            if rows:
                conn.execute(insert(METRICS), rows)

    def metrics(
        self, run_id: int, names: Iterable[str] | None = None, after_step: int = -1
    ) -> dict[str, list[tuple[int, float]]]:
        """A run's metric series with step above ``after_step``, each in step order."""
        query = (
            select(METRICS.c.name, METRICS.c.step, METRICS.c.value)
            .where(METRICS.c.run_id == run_id, METRICS.c.step > after_step)
            .order_by(METRICS.c.name, METRICS.c.step, METRICS.c.id)
        )
        if names is not None:
            query = query.where(METRICS.c.name.in_(list(names)))
        series: dict[str, list[tuple[int, float]]] = {}
        with self.engine.connect() as conn:
            for name, step, value in conn.execute(query):
                series.setdefault(name, []).append((int(step), float(value)))
        return series

    def add_checkpoint(
        self, run_id: int, step: int, path: str, eval_results: dict | None = None
    ) -> int:
        values = {
            "run_id": run_id,
            "step": validation.integer("step", step),
            "path": validation.text("path", str(path), max_len=_max_len(CHECKPOINTS.c.path)),
            "eval_results": validation.json_object("eval_results", eval_results),
            "created_at": _now(),
        }
        with self._writer.begin() as conn:
            _require(conn, RUNS, run_id, "run_id")
            return conn.execute(insert(CHECKPOINTS).values(**values)).inserted_primary_key[0]

    def checkpoints(self, run_id: int) -> list[dict]:
        """A run's checkpoints in step order."""
        return self._checkpoints(CHECKPOINTS.c.run_id == run_id, newest_first=False)

    def latest_checkpoint(self, world: str | None = None) -> dict | None:
        """The newest checkpoint of any run (of ``world``, when given)."""
        where = None if world is None else RUNS.c.world == self._world(world)
        found = self._checkpoints(where, newest_first=True, limit=1)
        return found[0] if found else None

    def _checkpoints(self, where, *, newest_first: bool, limit: int | None = None) -> list[dict]:
        order = (
            (CHECKPOINTS.c.id.desc(),) if newest_first else (CHECKPOINTS.c.step, CHECKPOINTS.c.id)
        )
        query = (
            select(CHECKPOINTS, RUNS.c.world, RUNS.c.preset)
            .join(RUNS, RUNS.c.id == CHECKPOINTS.c.run_id)
            .order_by(*order)
            .limit(limit)
        )
        if where is not None:
            query = query.where(where)
        with self.engine.connect() as conn:
            rows = conn.execute(query).mappings().all()
        return [{**row, "created_at": _iso(row["created_at"])} for row in rows]


def _player(row, last_seen_at: dt.datetime | None = None) -> Player:
    return Player(
        id=row.id,
        name=row.name,
        token=None,
        created_at=_utc(row.created_at),
        last_seen_at=last_seen_at or _utc(row.last_seen_at),
    )


def _require(conn: Connection, table, row_id: int, field: str) -> None:
    found = conn.execute(select(table.c.id).where(table.c.id == row_id)).scalar_one_or_none()
    if found is None:
        raise PoolError(f"{field} {row_id!r} does not exist")


def _open_episode(conn: Connection, episode_id: int):
    """The episode's row, locked for this transaction; refused when unknown or ended."""
    row = (
        conn.execute(select(EPISODES).where(EPISODES.c.id == episode_id).with_for_update())
        .mappings()
        .one_or_none()
    )
    if row is None:
        raise PoolError(f"episode {episode_id!r} does not exist")
    if row["outcome"] is not None:
        raise PoolError(f"episode {episode_id} has already ended ({row['outcome']})")
    return row


def _refuse_after_terminal(conn: Connection, episode_id: int, last_step: int) -> None:
    last = conn.execute(
        select(TRANSITIONS.c.terminated, TRANSITIONS.c.truncated).where(
            TRANSITIONS.c.episode_id == episode_id, TRANSITIONS.c.step == last_step
        )
    ).one()
    if last.terminated or last.truncated:
        raise PoolError(
            f"episode {episode_id} already stored its terminal step {last_step}; end it instead"
        )


def _episode_dict(row) -> dict:
    return {
        "id": row["id"],
        "source": row["source"],
        "world": row["world"],
        "seed": row["seed"],
        "player_id": row["player_id"],
        "player_name": row["player_name"],
        "run_id": row["run_id"],
        "outcome": row["outcome"],
        "return": float(row["total_return"]),
        "steps": int(row["steps"]),
        "sim_version": row["sim_version"],
        "layout_version": row["layout_version"],
        "meta": row["meta"],
        "started_at": _iso(row["started_at"]),
        "ended_at": _iso(row["ended_at"]),
    }


def _fetch_raw(conn: Connection, query) -> list[tuple]:
    """Plain DB-API tuples for the hot tailing query: no per-row result processing.

    Safe here because every selected column is already what the driver returns (ints,
    floats, bytes, booleans as 0/1) and every parameter is an int or a string.
    """
    compiled = query.compile(dialect=conn.dialect, compile_kwargs={"render_postcompile": True})
    params = compiled.construct_params()
    args = tuple(params[k] for k in compiled.positiontup) if compiled.positional else params
    cursor = conn.connection.driver_connection.cursor()
    try:
        cursor.execute(compiled.string, args)
        return cursor.fetchall()
    finally:
        cursor.close()


def _sources_of(conn: Connection, rows: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """(episode ids sorted, their sources) for the episodes of ``rows``: one small query
    instead of a join and a Python string per transition."""
    episode_ids = [row[1] for row in rows]
    query = (
        select(EPISODES.c.id, EPISODES.c.source)
        .where(EPISODES.c.id.between(min(episode_ids), max(episode_ids)))
        .order_by(EPISODES.c.id)
    )
    found = conn.execute(query).all()
    return np.array([r[0] for r in found], dtype=np.int64), np.array([r[1] for r in found])


def _decode(rows: list[tuple], sources: tuple[np.ndarray, np.ndarray]) -> TransitionBatch:
    """Rows (id, episode, reward, obs|action|next_obs, flags) to arrays: one ``frombuffer``
    over the joined blobs, one list per column, no per-row numpy."""
    n = len(rows)
    ids, episodes, rewards, blobs, flags = ([row[i] for row in rows] for i in range(5))
    packed = np.frombuffer(b"".join(blobs), dtype=np.float32).reshape(n, 2 * OBS_DIM + ACT_DIM)
    flag_arr = np.array(flags, dtype=np.int8)
    episode_ids, episode_sources = sources
    episode_arr = np.array(episodes, dtype=np.int64)
    source = episode_sources[np.searchsorted(episode_ids, episode_arr)]
    return TransitionBatch(
        ids=np.array(ids, dtype=np.int64),
        episode_ids=episode_arr,
        obs=packed[:, :OBS_DIM].copy(),
        actions=packed[:, OBS_DIM : OBS_DIM + ACT_DIM].copy(),
        rewards=np.array(rewards, dtype=np.float32),
        next_obs=packed[:, OBS_DIM + ACT_DIM :].copy(),
        terminated=(flag_arr & 1).astype(np.bool_),
        truncated=(flag_arr & 2).astype(np.bool_),
        source=source,
        is_demo=np.isin(source, DEMO_SOURCES),
    )
