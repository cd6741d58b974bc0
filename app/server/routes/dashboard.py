"""``/dashboard`` (operator page) and the scripts the public pages share under ``/ui/``."""

from __future__ import annotations

from fastapi import APIRouter

from app.server.errors import NotFound
from app.server.pages import page

router = APIRouter(include_in_schema=False)

ASSETS = ("plot.js", "dashboard.js", "leaderboard.js", "pages.css")


@router.get("/dashboard")
def dashboard_page():
    """The page is public; every operator action it offers asks the API with the token."""
    return page("dashboard.html")


@router.get("/ui/{name}")
def asset(name: str):
    if name not in ASSETS:
        raise NotFound(f"no asset {name!r}")
    return page(name)
