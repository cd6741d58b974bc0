"""Per-request lookups shared by the route modules (``Annotated`` dependencies)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Request


def _pool(request: Request):
    return request.app.state.pool


def _sessions(request: Request):
    return request.app.state.sessions


PoolDep = Annotated[Any, Depends(_pool)]
"""The transition pool of this server (``app.state.pool``)."""
SessionsDep = Annotated[Any, Depends(_sessions)]
"""The game-session manager of this server (``app.state.sessions``)."""
