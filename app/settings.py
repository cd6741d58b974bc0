"""One settings object, read from the environment (``NAVCOACH_*``).

Everything that must survive a restart lives under ``data_dir`` or in the database
named by ``database_url``; nothing else in the code reads environment variables.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

ENV_PREFIX = "NAVCOACH_"


@dataclass(frozen=True)
class Settings:
    data_dir: Path
    """Where the embedded SQLite file, checkpoints and exports live."""
    database_url: str
    """Any SQLAlchemy URL; defaults to a SQLite file under ``data_dir``."""
    operator_token: str | None
    """Operator secret for the dashboard; generated at first start when unset."""
    max_players: int
    """Game sessions one server holds before it refuses the next player."""

    @property
    def checkpoint_dir(self) -> Path:
        return self.data_dir / "checkpoints"

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> Settings:
        env = os.environ if environ is None else environ
        data_dir = Path(env.get(ENV_PREFIX + "DATA_DIR", "data")).expanduser().resolve()
        url = env.get(ENV_PREFIX + "DATABASE_URL") or f"sqlite:///{data_dir / 'navcoach.db'}"
        raw_max = env.get(ENV_PREFIX + "MAX_PLAYERS", "40")
        try:
            max_players = int(raw_max)
        except ValueError:
            raise ValueError(
                f"{ENV_PREFIX}MAX_PLAYERS must be an integer, got {raw_max!r}"
            ) from None
        if max_players < 1:
            raise ValueError(f"{ENV_PREFIX}MAX_PLAYERS must be at least 1, got {max_players}")
        return cls(
            data_dir=data_dir,
            database_url=url,
            operator_token=env.get(ENV_PREFIX + "OPERATOR_TOKEN") or None,
            max_players=max_players,
        )
