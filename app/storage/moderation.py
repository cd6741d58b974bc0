"""Moderation: an operator keeps a player or one episode out of training, and takes it back.

It is a soft flag (``players.excluded``, ``episodes.excluded``): the steps stay in the pool,
replays and the leaderboard still see them, and every change appends an audit entry to
``moderation_log`` (who: the operator token's label, when, why) in the same transaction.
Only the learner reads the flags: a demonstration is excluded when its episode or its player
is (see ``app.learner.demonstrations`` for how a running learner notices within one tail).
"""

from __future__ import annotations

from sqlalchemy import func, insert, or_, select, update

from app.storage import validation
from app.storage.base import EPISODES, MODERATION, PLAYERS, PoolBase, iso, max_len, now
from app.storage.models import CROWD_SOURCE, MODERATION_TARGETS
from app.storage.quality import LEARNER_SOURCES
from app.storage.records import StateConflict, UnknownId

_TABLES = {"player": PLAYERS, "episode": EPISODES}


class ModerationRecords(PoolBase):
    def exclude(self, target: str, target_id: int, *, operator: str, reason: str) -> dict:
        """Flag a player or an episode as excluded from training; returns the audit entry.

        ``UnknownId`` when it does not exist, ``StateConflict`` when it is excluded already or
        (an episode) is the learner's own self-play or evaluation rather than a demonstration.
        """
        return self._moderate(target, target_id, True, operator, reason)

    def restore(self, target: str, target_id: int, *, operator: str, reason: str) -> dict:
        """Take an exclusion back; ``StateConflict`` when it is not excluded (never was, or was
        restored already): nothing is written then, no audit entry either."""
        return self._moderate(target, target_id, False, operator, reason)

    def _moderate(self, target, target_id, exclude: bool, operator, reason) -> dict:
        target = validation.choice("target", target, MODERATION_TARGETS)
        target_id = validation.integer(f"{target} id", target_id, minimum=1)
        values = {
            "target": target,
            "target_id": target_id,
            "action": "exclude" if exclude else "restore",
            "operator": validation.text(
                "operator", operator, max_len=max_len(MODERATION.c.operator)
            ),
            "reason": validation.text("reason", reason, max_len=max_len(MODERATION.c.reason)),
            "at": now(),
        }
        table = _TABLES[target]
        columns = [table.c.excluded] + ([table.c.source] if target == "episode" else [])
        with self._writer.begin() as conn:
            row = conn.execute(
                select(*columns).where(table.c.id == target_id).with_for_update()
            ).one_or_none()
            if row is None:
                raise UnknownId(f"{target} {target_id} does not exist")
            if target == "episode" and row.source in LEARNER_SOURCES:
                raise StateConflict(
                    f"episode {target_id} is the learner's own ({row.source}), not a "
                    "demonstration: only demonstrations can be excluded from training"
                )
            if bool(row.excluded) == exclude:
                state = "already excluded" if exclude else "not excluded"
                raise StateConflict(f"{target} {target_id} is {state}; nothing changed")
            conn.execute(update(table).where(table.c.id == target_id).values(excluded=exclude))
            entry_id = conn.execute(insert(MODERATION).values(**values)).inserted_primary_key[0]
        return _entry({"id": entry_id, **values})

    def moderation_log(
        self, limit: int = 100, *, target: str | None = None, target_id: int | None = None
    ) -> list[dict]:
        """Audit entries, newest first; optionally of one target."""
        limit = validation.integer("limit", limit, minimum=1)
        query = select(MODERATION).order_by(MODERATION.c.id.desc()).limit(limit)
        if target is not None:
            query = query.where(
                MODERATION.c.target == validation.choice("target", target, MODERATION_TARGETS)
            )
        if target_id is not None:
            query = query.where(MODERATION.c.target_id == target_id)
        with self.engine.connect() as conn:
            return [_entry(row) for row in conn.execute(query).mappings()]

    def moderation_version(self) -> tuple[int, int]:
        """(entries, newest id) of the audit log: changes whenever a flag changes, including an
        entry with a lower id committing after a higher one (concurrent operators)."""
        with self.engine.connect() as conn:
            count, newest = conn.execute(
                select(func.count(), func.coalesce(func.max(MODERATION.c.id), 0))
            ).one()
        return int(count), int(newest)

    def crowd_personas(self, world: str) -> dict[int, str]:
        """Each player of ``world``'s crowd episodes and the persona it declared at the join
        (``navcoach crowd``'s synthetic players): what an operator excludes a persona by."""
        query = select(EPISODES.c.player_id, EPISODES.c.meta).where(
            EPISODES.c.world == self._world(world), EPISODES.c.source == CROWD_SOURCE
        )
        with self.engine.connect() as conn:
            return {
                int(player): str(meta["persona"])
                for player, meta in conn.execute(query)
                if player is not None and meta and "persona" in meta
            }

    def excluded_episodes(self, world: str) -> list[int]:
        """Ids of the demonstration episodes of ``world`` kept out of training: flagged
        themselves or played by a flagged player; ascending."""
        query = (
            select(EPISODES.c.id)
            .outerjoin(PLAYERS, PLAYERS.c.id == EPISODES.c.player_id)
            .where(
                EPISODES.c.world == self._world(world),
                EPISODES.c.source.not_in(LEARNER_SOURCES),
                or_(EPISODES.c.excluded.is_(True), PLAYERS.c.excluded.is_(True)),
            )
            .order_by(EPISODES.c.id)
        )
        with self.engine.connect() as conn:
            return [int(i) for i in conn.execute(query).scalars()]


def _entry(row) -> dict:
    return {
        "id": row["id"],
        "target": row["target"],
        "target_id": row["target_id"],
        "action": row["action"],
        "operator": row["operator"],
        "reason": row["reason"],
        "at": iso(row["at"]),
    }
