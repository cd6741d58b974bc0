"""What an episode left behind step by step: the poses a replay shows and the reward terms
the mission-end card adds up (both recorded by the game; see ``TransitionRow``)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from sqlalchemy import select

from app.game.reward import COMPONENTS
from app.storage import validation
from app.storage.base import TRANSITIONS, PoolBase
from app.storage.records import EpisodeTrace


class TraceQueries(PoolBase):
    def episode_trace(self, episode_id: int) -> EpisodeTrace | None:
        """Every stored step of an episode in step order, or None for an unknown episode."""
        episode_id = validation.integer("episode_id", episode_id, minimum=1)
        episode = self.get_episode(episode_id)  # type: ignore[attr-defined]
        if episode is None:
            return None
        query = (
            select(
                TRANSITIONS.c.step,
                TRANSITIONS.c.action,
                TRANSITIONS.c.reward,
                TRANSITIONS.c.next_obs,
                TRANSITIONS.c.pose,
                TRANSITIONS.c.reward_terms,
            )
            .where(TRANSITIONS.c.episode_id == episode_id)
            .order_by(TRANSITIONS.c.step)
        )
        with self.engine.connect() as conn:
            rows = conn.execute(query).all()
        return EpisodeTrace(
            episode=episode,
            steps=np.array([r.step for r in rows], dtype=np.int64),
            actions=_stack([r.action for r in rows], np.float32, 2),
            rewards=np.array([r.reward for r in rows], dtype=np.float64),
            next_obs=_stack([r.next_obs for r in rows], np.float32, None),
            poses=_stack([r.pose for r in rows], np.float64, 3),
            reward_terms=_stack([r.reward_terms for r in rows], np.float32, len(COMPONENTS)),
        )

    def reward_terms(self, episode_ids: Iterable[int]) -> dict:
        """Per reward term over the stored steps of some episodes: its sum and how many steps
        it was not zero. ``steps`` counts all their steps, ``recorded`` those with terms."""
        ids = [validation.integer("episode_id", e, minimum=1) for e in episode_ids]
        query = select(TRANSITIONS.c.reward_terms).where(TRANSITIONS.c.episode_id.in_(ids))
        with self.engine.connect() as conn:
            blobs = conn.execute(query).scalars().all()
        kept = [b for b in blobs if b is not None]
        terms = _stack(kept, np.float32, len(COMPONENTS)).astype(np.float64)
        return {
            "steps": len(blobs),
            "recorded": len(kept),
            "terms": {
                name: {"sum": float(terms[:, i].sum()), "steps": int((terms[:, i] != 0).sum())}
                for i, name in enumerate(COMPONENTS)
            },
        }


def _stack(blobs: list, dtype, width: int | None) -> np.ndarray:
    """Row blobs to an (N, width) array; a missing (NULL) row reads as NaN."""
    if width is None:
        width = len(blobs[0]) // np.dtype(dtype).itemsize if blobs else 0
    out = np.full((len(blobs), width), np.nan, dtype=dtype)
    for i, blob in enumerate(blobs):
        if blob is not None:
            out[i] = np.frombuffer(blob, dtype=dtype)
    return out
