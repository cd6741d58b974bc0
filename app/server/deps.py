"""Per-request lookups shared by the route modules."""

from __future__ import annotations

from fastapi import Request, WebSocket


def pool(request: Request):
    return request.app.state.pool


def sessions(connection: Request | WebSocket):
    return connection.app.state.sessions
