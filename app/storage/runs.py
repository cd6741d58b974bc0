"""Training runs as the dashboard and the server's supervisor see them: status and
heartbeat, metric series, checkpoints."""

from __future__ import annotations

from collections.abc import Iterable

from sqlalchemy import insert, select, update

from app.storage import checkpoint_ranking, credit, validation
from app.storage.base import CHECKPOINTS, METRICS, RUNS, PoolBase, iso, max_len, now, require, utc
from app.storage.models import RUN_STATUSES
from app.storage.records import DemoUsage, PoolError


class RunRecords(PoolBase):
    def create_run(self, world: str, preset: str, config: dict, *, status: str = "starting") -> int:
        """A new run: ``starting`` when its learner is being started now, ``queued`` when it is
        made ahead of its learner (no heartbeat is due until the learner runs)."""
        stamp = now()
        values = {
            "world": self._world(world),
            "preset": validation.text("preset", preset, max_len=max_len(RUNS.c.preset)),
            "config": validation.json_object("config", config, optional=False),
            "status": validation.choice("status", status, ("queued", "starting")),
            "step": 0,
            "created_at": stamp,
            "heartbeat_at": stamp,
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
        values: dict = {"heartbeat_at": now()}
        if status is not None:
            values["status"] = validation.choice("status", status, RUN_STATUSES)
        if step is not None:
            values["step"] = validation.integer("step", step)
        if pid is not None:
            values["pid"] = validation.integer("pid", pid, minimum=1)
        if message is not None:
            limit = max_len(RUNS.c.message)
            text = str(message)
            values["message"] = text if len(text) <= limit else text[: limit - 1] + "…"
        with self._writer.begin() as conn:
            require(conn, RUNS, run_id, "run_id")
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
        stamp = now()
        with self.engine.connect() as conn:
            rows = conn.execute(query).mappings().all()
        return [
            {
                **{k: row[k] for k in ("id", "world", "preset", "config", "status", "step")},
                "message": row["message"],
                "pid": row["pid"],
                "created_at": iso(row["created_at"]),
                "heartbeat_at": iso(row["heartbeat_at"]),
                "heartbeat_age_s": (stamp - utc(row["heartbeat_at"])).total_seconds(),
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
                "name": validation.text("metric name", name, max_len=max_len(METRICS.c.name)),
                "value": validation.finite(f"metric {name!r}", value),
            }
            for name, value in values.items()
        ]
        with self._writer.begin() as conn:
            require(conn, RUNS, run_id, "run_id")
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
        self,
        run_id: int,
        step: int,
        path: str,
        eval_results: dict | None = None,
        *,
        demo_usage: DemoUsage | None = None,
    ) -> int:
        """Record a checkpoint; ``demo_usage`` (the demonstrations sampled since the previous
        one) is stored in the same transaction (``credit.py``)."""
        usage = None if demo_usage is None else credit.checked(demo_usage)
        values = {
            "run_id": run_id,
            "step": validation.integer("step", step),
            "path": validation.text("path", str(path), max_len=max_len(CHECKPOINTS.c.path)),
            "eval_results": validation.json_object("eval_results", eval_results),
            "created_at": now(),
        }
        with self._writer.begin() as conn:
            require(conn, RUNS, run_id, "run_id")
            checkpoint_id = conn.execute(insert(CHECKPOINTS).values(**values)).inserted_primary_key[
                0
            ]
            if usage is not None:
                credit.write_usage(conn, run_id, checkpoint_id, usage)
            return checkpoint_id

    def set_final_eval(self, checkpoint_id: int, final_eval: dict) -> None:
        """Store the final evaluation of a run's chosen checkpoint (replacing an earlier one)."""
        value = validation.json_object("final_eval", final_eval, optional=False)
        with self._writer.begin() as conn:
            require(conn, CHECKPOINTS, checkpoint_id, "checkpoint_id")
            conn.execute(
                update(CHECKPOINTS)
                .where(CHECKPOINTS.c.id == checkpoint_id)
                .values(final_eval=value)
            )

    def checkpoints(self, run_id: int) -> list[dict]:
        """A run's checkpoints in step order; ``best`` marks the run's chosen one."""
        rows = self._checkpoints(CHECKPOINTS.c.run_id == run_id, newest_first=False)
        best = checkpoint_ranking.best_in_run(rows)
        return [{**row, "best": best is not None and row["id"] == best["id"]} for row in rows]

    def latest_checkpoint(self, world: str | None = None) -> dict | None:
        """The newest checkpoint of any run (of ``world``, when given)."""
        where = None if world is None else RUNS.c.world == self._world(world)
        found = self._checkpoints(where, newest_first=True, limit=1)
        return found[0] if found else None

    def best_checkpoint(self, world: str | None = None, run_id: int | None = None) -> dict | None:
        """The checkpoint a user gets (:mod:`app.storage.checkpoint_ranking`): the chosen one of
        ``run_id``, or of the best run (of ``world``, when given); it carries ``selection``."""
        if run_id is not None:
            where = CHECKPOINTS.c.run_id == run_id
        else:
            where = None if world is None else RUNS.c.world == self._world(world)
        by_run: dict[int, list[dict]] = {}
        for row in self._checkpoints(where, newest_first=False):
            by_run.setdefault(row["run_id"], []).append(row)
        chosen = [checkpoint_ranking.best_in_run(rows) for rows in by_run.values()]
        best = checkpoint_ranking.best_across_runs(chosen)
        if best is None:
            return None
        return {**best, "selection": checkpoint_ranking.selection(best, len(chosen))}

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
        return [{**row, "created_at": iso(row["created_at"])} for row in rows]
