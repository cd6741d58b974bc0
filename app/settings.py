"""One settings object, read from the environment (``NAVCOACH_*``).

Everything that must survive a restart lives under ``data_dir`` or in the database
named by ``database_url``; nothing else in the code reads environment variables.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

ENV_PREFIX = "NAVCOACH_"
BOT_DRIVER_RULES = ("open", "operator")
"""Values of ``NAVCOACH_BOT_DRIVERS`` (see ``Settings.bot_drivers``); the first is the default."""


def env_name(field: str) -> str:
    """The environment variable of a settings field: ``data_dir`` -> ``NAVCOACH_DATA_DIR``."""
    return ENV_PREFIX + field.upper()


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
    max_sessions_per_player: int = 2
    """Games one player token may hold at once; a further join is refused (not a takeover:
    a leaked or shared token must not be able to close the owner's game)."""
    max_sessions_per_address: int = 10
    """Games one client address may hold at once (a classroom behind one NAT shares it)."""
    players_per_minute: int = 20
    """New players one client address may create per minute (token bucket, burst as large)."""
    joins_per_minute: int = 30
    """Game joins one client address may attempt per minute (token bucket, burst as large)."""
    max_body_bytes: int = 65_536
    """Largest HTTP request body; a larger one is answered 413 before it is read."""
    operator_label: str = "operator"
    """Who the operator token stands for in the moderation audit log (``who``)."""
    sqlite_busy_timeout_ms: int = 60_000
    """How long one SQLite write of the server waits for another process's write lock before
    it fails and the step writer queues it for a retry (``docs/operating.md``); a PostgreSQL
    pool ignores it."""
    bot_drivers: str = "open"
    """Who may join a game as a non-human driver (``scripted``, ``crowd``): ``open``, any
    player (development, experiments, benchmarks); ``operator``, only a join that carries the
    operator token, so a page player cannot pass its play off as a bot's or a bot's as a
    person's demonstrations."""

    @property
    def checkpoint_dir(self) -> Path:
        return self.data_dir / "checkpoints"

    def to_env(self) -> dict[str, str]:
        """These settings as the ``NAVCOACH_*`` variables ``from_env`` reads back (unset
        fields are left out), so a child process gets them without a command line."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return {env_name(k): str(v) for k, v in values.items() if v is not None}

    @classmethod
    def from_env(cls, environ: dict[str, str] | None = None) -> Settings:
        env = os.environ if environ is None else environ
        data_dir = Path(env.get(env_name("data_dir"), "data")).expanduser().resolve()
        url = env.get(env_name("database_url")) or f"sqlite:///{data_dir / 'navcoach.db'}"
        return cls(
            data_dir=data_dir,
            database_url=url,
            operator_token=env.get(env_name("operator_token")) or None,
            max_players=_positive_int(env, "max_players", 40),
            max_sessions_per_player=_positive_int(env, "max_sessions_per_player", 2),
            max_sessions_per_address=_positive_int(env, "max_sessions_per_address", 10),
            players_per_minute=_positive_int(env, "players_per_minute", 20),
            joins_per_minute=_positive_int(env, "joins_per_minute", 30),
            max_body_bytes=_positive_int(env, "max_body_bytes", 65_536),
            operator_label=_label(env, "operator_label", "operator"),
            sqlite_busy_timeout_ms=_positive_int(env, "sqlite_busy_timeout_ms", 60_000),
            bot_drivers=_choice(env, "bot_drivers", BOT_DRIVER_RULES),
        )


def _choice(env, field: str, choices: tuple[str, ...]) -> str:
    """One of ``choices``, the first by default."""
    name = env_name(field)
    value = env.get(name, choices[0])
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def _positive_int(env, field: str, default: int) -> int:
    name = env_name(field)
    raw = env.get(name, str(default))
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"{name} must be an integer, got {raw!r}") from None
    if value < 1:
        raise ValueError(f"{name} must be at least 1, got {value}")
    return value


LABEL_MAX = 64
"""Longest operator label (the audit log's column)."""


def _label(env, field: str, default: str) -> str:
    name = env_name(field)
    value = env.get(name, default).strip()
    if not value or len(value) > LABEL_MAX or not value.isprintable():
        raise ValueError(f"{name} must be 1-{LABEL_MAX} printable characters, got {value!r}")
    return value
