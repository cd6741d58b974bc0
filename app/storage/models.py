"""The pool's tables as SQLAlchemy models: the one description that the migrations must match.

Arrays (observations, actions) are float32 bytes in one column each rather than 60 numeric
columns: a transition row stays about 250 bytes and decodes with a single ``np.frombuffer``.
The schema is created and changed only by the Alembic migrations in ``migrations/``; a test
checks that they agree with these models.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    UniqueConstraint,
    false,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

NAME_MAX = 32
"""Longest display name a player may choose, after trimming."""

SOURCES = ("human", "scripted", "crowd", "agent", "eval")
"""Who produced an episode: a player, the scripted demonstrator, a synthetic keyboard player
(``navcoach crowd``, its persona in the episode's ``meta``), self-play, or an evaluation."""
CROWD_SOURCE = "crowd"
DEMO_SOURCES = ("human", "scripted", "crowd")
"""Sources whose steps the learner can keep as permanent demonstrations."""
DEFAULT_DEMO_SOURCES = ("human", "scripted")
"""What a run takes unless told: the synthetic crowd (``navcoach crowd``) only on request
(``--demo-sources crowd``), so a load test against a live server never trains its learner."""
RANKED_SOURCES = ("human", "scripted")
"""Sources on the leaderboard: people, and the scripted demonstrator marked as such; the
synthetic crowd never, so a load test or an experiment cannot push people down it."""
OUTCOMES = ("arrived", "collided", "timeout", "aborted", "truncated")
"""How an episode ended; ``truncated``: its steps stop before a gap that can no longer be
filled (steps lost in storage), and its last stored step is flagged truncated."""
KEY_MAX = 32
"""Longest episode key (the server's writer uses 32 hex digits)."""
RUN_STATUSES = ("queued", "starting", "running", "finished", "stopped", "failed")
"""``queued``: made ahead of its learner (``navcoach experiment`` makes all its runs first and
starts them a few at a time), so a server starting on the pool leaves it alone instead of
failing it for a missing heartbeat; the learner sets ``running`` when it starts."""
MODERATION_TARGETS = ("player", "episode")
"""What an operator can exclude from training (and restore)."""
MODERATION_ACTIONS = ("exclude", "restore")
OPERATOR_MAX = 64
"""Longest operator label an audit entry keeps."""
REASON_MAX = 500
"""Longest reason an audit entry keeps."""

# Row ids of the transition table are the tailing watermark, so they must be 64-bit on
# PostgreSQL and the rowid alias on SQLite (where only INTEGER PRIMARY KEY is one).
BigId = BigInteger().with_variant(Integer, "sqlite")

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class PlayerRow(Base):
    __tablename__ = "players"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(NAME_MAX))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    """SHA-256 hex of the player's secret token; the token itself is never stored."""
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    last_seen_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    excluded: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    """An operator keeps every demonstration of this player out of training (the steps stay
    in the pool; ``moderation_log`` says who, when and why)."""


class RunRow(Base):
    __tablename__ = "training_runs"
    __table_args__ = (CheckConstraint(_in("status", RUN_STATUSES), name="status"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    world: Mapped[str] = mapped_column(String(64))
    preset: Mapped[str] = mapped_column(String(32))
    config: Mapped[dict] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16))
    step: Mapped[int] = mapped_column(BigInteger, default=0)
    message: Mapped[str | None] = mapped_column(String(500))
    pid: Mapped[int | None] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    heartbeat_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class EpisodeRow(Base):
    __tablename__ = "episodes"
    __table_args__ = (
        CheckConstraint(_in("source", SOURCES), name="source"),
        CheckConstraint(f"outcome IS NULL OR {_in('outcome', OUTCOMES)}", name="outcome"),
        Index("ix_episodes_world_source", "world", "source"),
        Index("ix_episodes_player_id", "player_id"),
        Index("ix_episodes_open", "outcome"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    source: Mapped[str] = mapped_column(String(16))
    player_id: Mapped[int | None] = mapped_column(ForeignKey("players.id"))
    run_id: Mapped[int | None] = mapped_column(ForeignKey("training_runs.id"))
    world: Mapped[str] = mapped_column(String(64))
    seed: Mapped[int | None] = mapped_column(BigInteger)
    sim_version: Mapped[str] = mapped_column(String(128))
    layout_version: Mapped[str] = mapped_column(String(64))
    meta: Mapped[dict | None] = mapped_column(JSON)
    outcome: Mapped[str | None] = mapped_column(String(16))
    """NULL while the episode is open."""
    total_return: Mapped[float] = mapped_column(Float, default=0.0)
    """Sum of the stored rewards, kept in step with every appended batch."""
    steps: Mapped[int] = mapped_column(Integer, default=0)
    """Number of stored transitions; also the next step index."""
    key: Mapped[str | None] = mapped_column(String(KEY_MAX), unique=True)
    """The writer's own name for the episode: a retried start whose acknowledgement was lost
    (a connection cut after the commit) finds this row instead of opening a second one."""
    writer: Mapped[str | None] = mapped_column(String(200))
    """``host:pid:session`` of the process that opened it: tells a leftover from a live game."""
    started_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))
    last_step_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    ended_at: Mapped[dt.datetime | None] = mapped_column(DateTime(timezone=True))
    excluded: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    """An operator keeps this episode's steps out of training (they stay in the pool)."""


class TransitionRow(Base):
    __tablename__ = "transitions"
    __table_args__ = (
        UniqueConstraint("episode_id", "step"),
        {"sqlite_autoincrement": True},  # never reuse an id: ids are the tailing watermark
    )

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id"))
    step: Mapped[int] = mapped_column(Integer)
    obs: Mapped[bytes] = mapped_column(LargeBinary)
    action: Mapped[bytes] = mapped_column(LargeBinary)
    reward: Mapped[float] = mapped_column(Float)
    next_obs: Mapped[bytes] = mapped_column(LargeBinary)
    terminated: Mapped[bool] = mapped_column(Boolean)
    truncated: Mapped[bool] = mapped_column(Boolean)
    pose: Mapped[bytes | None] = mapped_column(LargeBinary)
    """float64 (x, y, yaw) of the robot after the step, so a replay shows what happened;
    NULL where the writer did not record it (self-play, episodes stored before replays)."""
    reward_terms: Mapped[bytes | None] = mapped_column(LargeBinary)
    """float32 reward terms of the step in ``app.game.reward.COMPONENTS`` order (their sum
    is ``reward``), for the mission-end card; NULL where not recorded."""


class CheckpointRow(Base):
    __tablename__ = "checkpoints"
    __table_args__ = (Index("ix_checkpoints_run_id_step", "run_id", "step"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("training_runs.id"))
    step: Mapped[int] = mapped_column(BigInteger)
    path: Mapped[str] = mapped_column(String(1024))
    eval_results: Mapped[dict | None] = mapped_column(JSON)
    final_eval: Mapped[dict | None] = mapped_column(JSON)
    """The larger evaluation of the run's chosen checkpoint, made when the run ended."""
    created_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class MetricRow(Base):
    __tablename__ = "metrics"
    __table_args__ = (Index("ix_metrics_run_id_name_step", "run_id", "name", "step"),)

    id: Mapped[int] = mapped_column(BigId, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("training_runs.id"))
    step: Mapped[int] = mapped_column(BigInteger)
    name: Mapped[str] = mapped_column(String(64))
    value: Mapped[float] = mapped_column(Float)


class ModerationRow(Base):
    """The audit log of exclusions and restorations: appended to, never changed."""

    __tablename__ = "moderation_log"
    __table_args__ = (
        CheckConstraint(_in("target", MODERATION_TARGETS), name="target"),
        CheckConstraint(_in("action", MODERATION_ACTIONS), name="action"),
        Index("ix_moderation_log_target", "target", "target_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    target: Mapped[str] = mapped_column(String(16))
    target_id: Mapped[int] = mapped_column(Integer)
    action: Mapped[str] = mapped_column(String(16))
    operator: Mapped[str] = mapped_column(String(OPERATOR_MAX))
    """The label of the operator token that acted."""
    reason: Mapped[str] = mapped_column(String(REASON_MAX))
    at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class EpisodeQualityRow(Base):
    """A demonstration's quality, computed from its stored steps when it ended
    (``app.storage.quality``)."""

    __tablename__ = "episode_quality"

    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id"), primary_key=True)
    return_per_step: Mapped[float] = mapped_column(Float)
    proximity_share: Mapped[float] = mapped_column(Float)
    """Share of steps that ended inside the reward's proximity distance of an obstacle."""
    action_jitter: Mapped[float] = mapped_column(Float)
    """Mean change of the action from one step to the next, in units of each action's range."""
    score: Mapped[float] = mapped_column(Float)
    """The terms above and the outcome in one number in [0, 1] (``quality.score``)."""
    computed_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class DemoLearningRow(Base):
    """What a training run made of a demonstration episode: how often it sampled its steps and
    the summed absolute TD error of those samples (written back at every checkpoint)."""

    __tablename__ = "demo_learning"
    __table_args__ = (Index("ix_demo_learning_episode_id", "episode_id"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("training_runs.id"), primary_key=True)
    episode_id: Mapped[int] = mapped_column(ForeignKey("episodes.id"), primary_key=True)
    samples: Mapped[int] = mapped_column(BigInteger)
    td_abs_sum: Mapped[float] = mapped_column(Float)
    updated_at: Mapped[dt.datetime] = mapped_column(DateTime(timezone=True))


class DemoCreditRow(Base):
    """How often a player's demonstrations were sampled between a checkpoint and the one
    before it: one row per player and checkpoint (not per sample)."""

    __tablename__ = "demo_credit"
    __table_args__ = (
        UniqueConstraint("checkpoint_id", "player_id"),
        Index("ix_demo_credit_player_id", "player_id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    checkpoint_id: Mapped[int] = mapped_column(ForeignKey("checkpoints.id"))
    player_id: Mapped[int] = mapped_column(ForeignKey("players.id"))
    samples: Mapped[int] = mapped_column(BigInteger)
