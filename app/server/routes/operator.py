"""Operator token set-up at start and ``GET /api/operator/check`` for the dashboard's login."""

from __future__ import annotations

from fastapi import APIRouter, Depends, FastAPI

from app.server.auth import FileHashStore, require_operator, setup_operator_auth

router = APIRouter(prefix="/api/operator", tags=["operator"])

TOKEN_HASH_FILE = "operator_token.hash"


async def startup(app: FastAPI) -> None:
    store = FileHashStore(app.state.settings.data_dir / TOKEN_HASH_FILE)
    app.state.operator_auth = setup_operator_auth(app.state.settings.operator_token, store)


@router.get("/check", dependencies=[Depends(require_operator)])
def check() -> dict[str, bool]:
    """200 when the bearer token is the operator's; 401 without one, 403 for a wrong one."""
    return {"operator": True}
