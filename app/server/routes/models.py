"""``/api/models/latest``: the newest trained actor (optionally of one world) and its card."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse

from app.server.errors import NotFound
from app.server.model_files import Format, actor_file, checkpoint_card
from app.server.params import World

router = APIRouter(prefix="/api/models", tags=["models"])

WorldQuery = Annotated[World | None, Query(description="only this world's runs")]


def _latest(request: Request, world: str | None) -> dict:
    checkpoint = request.app.state.pool.latest_checkpoint(world=world)
    if checkpoint is None:
        where = f" for world {world!r}" if world else ""
        raise NotFound(f"no trained actor yet{where}")
    return checkpoint


@router.get(
    "/latest",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def latest_actor(request: Request, format: Format = "onnx", world: WorldQuery = None):
    """Download the newest checkpoint's actor; the model card is in ``X-Model-Card``."""
    return actor_file(request, _latest(request, world), format)


@router.get("/latest/card")
def latest_card(request: Request, world: WorldQuery = None) -> dict:
    return checkpoint_card(request, _latest(request, world))
