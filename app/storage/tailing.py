"""The hot path of tailing: fetch a chunk as plain driver tuples and decode it to arrays
without per-row numpy work."""

from __future__ import annotations

import numpy as np
from sqlalchemy import Connection, Integer, LargeBinary, Select, cast, select

from app.game.layout import ACT_DIM, OBS_DIM
from app.storage.base import EPISODES, TRANSITIONS
from app.storage.models import DEMO_SOURCES
from app.storage.records import TransitionBatch


def chunk_query(episode_filters: list, chunk_size: int) -> Select:
    """The next ``chunk_size`` transitions in id order (add ``id > watermark``), of the
    episodes matching ``episode_filters``.

    Each row is (id, episode_id, reward, obs|action|next_obs as one blob, terminated +
    2 * truncated): fewer Python objects per row is most of what a chunk costs to fetch.
    """
    query = select(
        TRANSITIONS.c.id,
        TRANSITIONS.c.episode_id,
        TRANSITIONS.c.reward,
        cast(
            TRANSITIONS.c.obs.concat(TRANSITIONS.c.action).concat(TRANSITIONS.c.next_obs),
            LargeBinary,
        ),
        cast(TRANSITIONS.c.terminated, Integer) + 2 * cast(TRANSITIONS.c.truncated, Integer),
    )
    if episode_filters:
        matching = select(EPISODES.c.id).where(*episode_filters)
        query = query.where(TRANSITIONS.c.episode_id.in_(matching))
    return query.order_by(TRANSITIONS.c.id).limit(chunk_size)


def fetch_rows(conn: Connection, query) -> list[tuple]:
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


def episode_sources(conn: Connection, rows: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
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


def decode(rows: list[tuple], sources: tuple[np.ndarray, np.ndarray]) -> TransitionBatch:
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
