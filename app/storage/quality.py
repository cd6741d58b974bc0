"""Demonstration quality: one record per ended demonstration episode, computed from its
stored steps, and the views the dashboard, the API and the learner read.

The terms come from what is stored, so episodes of every demonstration source get them alike
(human, scripted, crowd; the learner's own ``agent`` and ``eval`` episodes get none):

- ``return_per_step``: the reward's own judgement, the stored return over the stored steps;
- ``proximity_share``: share of steps whose nearest laser range after the step is below the
  reward's ``proximity_distance`` (``app.game.reward``; collision steps, nearer still, count);
- ``action_jitter``: mean ``|a_t - a_(t-1)|`` over consecutive steps, each action in units of
  its range (v in 0..1, w in -1..1) and the two averaged: 0 is a steady hand, 1 flips between
  both bounds every step (a keyboard player tapping left and right);
- ``progress``: ``return_per_step`` over ``BEST_STEP_REWARD`` (the reward of a step at full
  speed straight at the goal), clipped to [0, 1]: a drive the reward itself scores at or
  below 0 a step (idling, creeping, hugging obstacles) is worth nothing as a demonstration;
- ``score = OUTCOME_WEIGHT[outcome] * (1 - proximity_share) * (1 - action_jitter) * progress``
  in [0, 1].

The progress factor came with the first crowd recording (docs/results/): without it a
griefer who idled through a whole mission (a timeout, no jitter, never near an obstacle:
-3.0 a step) scored 0.50, above four cautious novices (0.48-0.49) and level with a
``demo_quality_min`` of 0.5, and a reckless arrival that spent 7% of its steps inside the
proximity zone (0.3 a step) scored 0.91, next to an expert's 0.94 (7.9 a step).

The learner's side (the mean absolute TD error of the samples that the newest run drawing the
episode took of it) is in ``demo_learning``, which the learner writes back per checkpoint.

A record is written in the transaction that ends the episode (``Pool.end_episode`` and its
siblings); ``fill_quality`` computes the ones a pool lacks (episodes that ended before records
existed). Nothing is ever deleted: a low score only informs the learner's selection.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from sqlalchemy import Connection, and_, case, func, select

from app.game.config import EnvConfig, LaserConfig, RewardConfig, RobotConfig
from app.game.layout import ACT_DIM, ACTION_HIGH, ACTION_LOW, LASER, OBS_DIM
from app.storage import credit, validation
from app.storage.base import (
    DEMO_LEARNING,
    EPISODES,
    PLAYERS,
    QUALITY,
    TRANSITIONS,
    PoolBase,
    chunks,
    iso,
    now,
)

LEARNER_SOURCES = ("agent", "eval")
"""The learner's own episodes: not demonstrations, so they get no quality record."""
OUTCOME_WEIGHT = {
    "arrived": 1.0,
    "timeout": 0.5,
    "aborted": 0.5,
    "truncated": 0.5,
    "collided": 0.0,
}
"""The outcome as the reward ranks it: an arrival is what a demonstration should show, a crash
what it should not; a drive that did neither (timed out, left, cut short) counts half. A first
definition, stated rather than measured: issue 14's experiments calibrate it, which is why the
learner's selection by score is off by default (``LearnerConfig.demo_quality_min``)."""
BEST_STEP_REWARD = RewardConfig().progress_gain * RobotConfig().v_max * EnvConfig().control_dt
"""The progress term of one step at full speed straight at the goal (10.92 with the defaults):
the scale of ``progress``."""
FILL_BATCH = 200
"""Episodes per transaction when ``fill_quality`` catches up."""


def measure(outcome: str, total_return: float, actions: np.ndarray, next_obs: np.ndarray) -> dict:
    """The record's terms for one episode from its stored actions (N, ACT_DIM) and next
    observations (N, OBS_DIM); an episode without steps scores 0."""
    n = len(actions)
    if n == 0:
        return {"return_per_step": 0.0, "proximity_share": 0.0, "action_jitter": 0.0, "score": 0.0}
    per_step = float(total_return) / n
    laser_m = next_obs[:, LASER].min(axis=1).astype(np.float64) * LaserConfig().range_max
    proximity = float(np.mean(laser_m < RewardConfig().proximity_distance))
    span = np.subtract(ACTION_HIGH, ACTION_LOW)
    jitter = float(np.mean(np.abs(np.diff(actions, axis=0)) / span)) if n > 1 else 0.0
    progress = min(1.0, max(0.0, per_step / BEST_STEP_REWARD))
    score = OUTCOME_WEIGHT[outcome] * (1.0 - proximity) * (1.0 - jitter) * progress
    return {
        "return_per_step": per_step,
        "proximity_share": proximity,
        "action_jitter": jitter,
        "score": score,
    }


def record(conn: Connection, episode_ids: Iterable[int]) -> int:
    """Compute and store the record of each ended demonstration episode in ``episode_ids``
    that has none yet; returns how many were written."""
    ids = list(episode_ids)
    if not ids:
        return 0
    due = conn.execute(
        select(EPISODES.c.id, EPISODES.c.outcome, EPISODES.c.total_return).where(
            EPISODES.c.id.in_(ids), _lacks_record()
        )
    ).all()
    stamp = now()
    rows = []
    for episode_id, outcome, total_return in due:
        steps = conn.execute(
            select(TRANSITIONS.c.action, TRANSITIONS.c.next_obs)
            .where(TRANSITIONS.c.episode_id == episode_id)
            .order_by(TRANSITIONS.c.step)
        ).all()
        actions = np.frombuffer(b"".join(s[0] for s in steps), np.float32).reshape(-1, ACT_DIM)
        next_obs = np.frombuffer(b"".join(s[1] for s in steps), np.float32).reshape(-1, OBS_DIM)
        terms = measure(outcome, total_return, actions, next_obs)
        rows.append({"episode_id": episode_id, **terms, "computed_at": stamp})
    if rows:
        _insert_new(conn, rows)
    return len(rows)


def _lacks_record():
    """Ended demonstration episodes without a quality record."""
    has = select(QUALITY.c.episode_id).where(QUALITY.c.episode_id == EPISODES.c.id).exists()
    return and_(EPISODES.c.outcome.is_not(None), EPISODES.c.source.not_in(LEARNER_SOURCES), ~has)


def _insert_new(conn: Connection, rows: list[dict]) -> None:
    """Insert records, skipping an episode another process recorded meanwhile (two servers
    catching up on one PostgreSQL pool compute the same records)."""
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    conn.execute(insert(QUALITY).on_conflict_do_nothing(index_elements=["episode_id"]), rows)


class QualityQueries(PoolBase):
    def fill_quality(self) -> int:
        """Compute every missing record (episodes that ended before records existed); returns
        how many were written. Batches of ``FILL_BATCH``, each its own transaction."""
        written = 0
        while True:
            with self.engine.connect() as conn:
                ids = conn.execute(
                    select(EPISODES.c.id).where(_lacks_record()).order_by(EPISODES.c.id)
                    .limit(FILL_BATCH)
                ).scalars().all()  # fmt: skip
            if not ids:
                return written
            with self._writer.begin() as conn:
                written += record(conn, ids)

    def episode_scores(self, episode_ids: Iterable[int]) -> dict[int, float]:
        """Quality score of each of ``episode_ids`` that has a record (open ones have none)."""
        found: dict[int, float] = {}
        with self.engine.connect() as conn:
            for part in chunks(sorted({int(i) for i in episode_ids})):
                query = select(QUALITY.c.episode_id, QUALITY.c.score).where(
                    QUALITY.c.episode_id.in_(part)
                )
                found.update({int(e): float(s) for e, s in conn.execute(query)})
        return found

    def demonstration_quality(
        self,
        *,
        episode_id: int | None = None,
        world: str | None = None,
        player_id: int | None = None,
        limit: int = 50,
    ) -> list[dict]:
        """Demonstration episodes with their quality record (None while open), their moderation
        flags and what the newest run that sampled them made of them; newest first."""
        limit = validation.integer("limit", limit, minimum=1)
        query = (
            select(
                EPISODES.c.id,
                EPISODES.c.source,
                EPISODES.c.world,
                EPISODES.c.player_id,
                EPISODES.c.outcome,
                EPISODES.c.steps,
                EPISODES.c.total_return,
                EPISODES.c.meta,
                EPISODES.c.excluded,
                EPISODES.c.started_at,
                PLAYERS.c.name.label("player_name"),
                PLAYERS.c.excluded.label("player_excluded"),
                *(QUALITY.c[name] for name in ("return_per_step", "proximity_share")),
                *(QUALITY.c[name] for name in ("action_jitter", "score", "computed_at")),
            )
            .outerjoin(PLAYERS, PLAYERS.c.id == EPISODES.c.player_id)
            .outerjoin(QUALITY, QUALITY.c.episode_id == EPISODES.c.id)
            .where(EPISODES.c.source.not_in(LEARNER_SOURCES))
            .order_by(EPISODES.c.id.desc())
            .limit(limit)
        )
        if episode_id is not None:
            query = query.where(EPISODES.c.id == episode_id)
        if world is not None:
            query = query.where(EPISODES.c.world == self._world(world))
        if player_id is not None:
            query = query.where(EPISODES.c.player_id == player_id)
        with self.engine.connect() as conn:
            rows = conn.execute(query).mappings().all()
            learned = _newest_learning(conn, [row["id"] for row in rows])
        return [_quality_dict(row, learned.get(row["id"])) for row in rows]

    def player_quality(
        self, *, world: str | None = None, player_id: int | None = None, limit: int = 100
    ) -> list[dict]:
        """Per player: their demonstration episodes' mean quality terms, how many of them are
        excluded, the player's own flag, and how often training sampled their steps; best
        mean score first."""
        limit = validation.integer("limit", limit, minimum=1)
        if world is not None:
            world = self._world(world)
        mean = {name: func.avg(QUALITY.c[name]).label(name) for name in _TERMS}
        query = (
            select(
                PLAYERS.c.id,
                PLAYERS.c.name,
                PLAYERS.c.excluded,
                func.count(EPISODES.c.id).label("episodes"),
                func.count(QUALITY.c.episode_id).label("rated"),
                func.sum(case((EPISODES.c.excluded, 1), else_=0)).label("excluded_n"),
                *mean.values(),
            )
            .join(EPISODES, EPISODES.c.player_id == PLAYERS.c.id)
            .outerjoin(QUALITY, QUALITY.c.episode_id == EPISODES.c.id)
            .where(EPISODES.c.source.not_in(LEARNER_SOURCES))
            .group_by(PLAYERS.c.id, PLAYERS.c.name, PLAYERS.c.excluded)
            .order_by(func.coalesce(mean["score"], -1.0).desc(), PLAYERS.c.id)
            .limit(limit)
        )
        if world is not None:
            query = query.where(EPISODES.c.world == world)
        if player_id is not None:
            query = query.where(PLAYERS.c.id == player_id)
        with self.engine.connect() as conn:
            rows = conn.execute(query).mappings().all()
            used = credit.totals(conn, world, [row["id"] for row in rows])
        return [
            {
                "player_id": row["id"],
                "name": row["name"],
                "excluded": bool(row["excluded"]),
                "episodes": int(row["episodes"]),
                "rated_episodes": int(row["rated"]),
                "excluded_episodes": int(row["excluded_n"] or 0),
                **{f"mean_{name}": _maybe(row[name]) for name in _TERMS},
                "used_in_training": used.get(row["id"], 0),
            }
            for row in rows
        ]


_TERMS = ("score", "return_per_step", "proximity_share", "action_jitter")


def _maybe(value) -> float | None:
    return None if value is None else float(value)


def _newest_learning(conn: Connection, episode_ids: list[int]) -> dict[int, dict]:
    """Per episode, the newest run that sampled it: its id, samples and mean |TD error|."""
    found: dict[int, dict] = {}
    for part in chunks(episode_ids):
        query = (
            select(DEMO_LEARNING)
            .where(DEMO_LEARNING.c.episode_id.in_(part))
            .order_by(DEMO_LEARNING.c.run_id.desc())
        )
        for row in conn.execute(query).mappings():
            found.setdefault(
                row["episode_id"],
                {
                    "run_id": row["run_id"],
                    "samples": int(row["samples"]),
                    "td_error": float(row["td_abs_sum"]) / max(int(row["samples"]), 1),
                    "updated_at": iso(row["updated_at"]),
                },
            )
    return found


def _quality_dict(row, learned: dict | None) -> dict:
    has = row["score"] is not None
    return {
        "episode_id": row["id"],
        "source": row["source"],
        "world": row["world"],
        "player_id": row["player_id"],
        "player_name": row["player_name"],
        "meta": row["meta"],
        "outcome": row["outcome"],
        "steps": int(row["steps"]),
        "return": float(row["total_return"]),
        "started_at": iso(row["started_at"]),
        "excluded": bool(row["excluded"]),
        "player_excluded": bool(row["player_excluded"]),
        "quality": {
            **{name: float(row[name]) for name in _TERMS},
            "computed_at": iso(row["computed_at"]),
        }
        if has
        else None,
        "learner": learned,
    }
