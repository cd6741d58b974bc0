"""Static pages and their scripts from ``web/``, sent as files (no CDN, no build step)."""

from __future__ import annotations

from pathlib import Path

from fastapi.responses import FileResponse

WEB_DIR = Path(__file__).resolve().parents[2] / "web"
"""The repository's ``web/`` folder (the Dockerfile keeps the source tree beside the install)."""

MEDIA_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css"}
NO_CACHE = {"Cache-Control": "no-cache"}


def page(name: str) -> FileResponse:
    path = WEB_DIR / name
    return FileResponse(path, media_type=MEDIA_TYPES[path.suffix], headers=NO_CACHE)


def world_names() -> list[str]:
    from app.game.worlds import list_worlds

    return list_worlds()
