"""``GET /api/health``: liveness plus the database's reachability, for load balancers."""

from __future__ import annotations

from fastapi import APIRouter, Request

from app import __version__

router = APIRouter(prefix="/api", tags=["health"])


@router.get("/health")
def health(request: Request) -> dict:
    return {"status": "ok", "version": __version__, "database": request.app.state.pool.ping()}
