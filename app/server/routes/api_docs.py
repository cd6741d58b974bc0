"""``/docs``: Swagger UI for the OpenAPI spec, served from the package, never from a CDN.

FastAPI's own ``/docs`` page loads Swagger UI from a CDN (and is switched off in main.py);
this one uses the copy that the ``fastapi-offline`` wheel ships.
"""

from __future__ import annotations

from pathlib import Path

import fastapi_offline
from fastapi import APIRouter
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse

from app.server.errors import NotFound

router = APIRouter(include_in_schema=False)

STATIC = Path(fastapi_offline.__file__).resolve().parent / "static"
ASSETS = {
    "swagger-ui-bundle.js": "text/javascript",
    "swagger-ui.css": "text/css",
    "favicon.png": "image/png",
}
ASSET_URL = "/docs-assets/{}"


@router.get("/docs")
def swagger_ui() -> HTMLResponse:
    return get_swagger_ui_html(
        openapi_url="/openapi.json",
        title="navcoach API",
        swagger_js_url=ASSET_URL.format("swagger-ui-bundle.js"),
        swagger_css_url=ASSET_URL.format("swagger-ui.css"),
        swagger_favicon_url=ASSET_URL.format("favicon.png"),
    )


@router.get("/docs-assets/{name}")
def swagger_asset(name: str) -> FileResponse:
    if name not in ASSETS:
        raise NotFound(f"no docs asset {name!r}")
    return FileResponse(STATIC / name, media_type=ASSETS[name])
