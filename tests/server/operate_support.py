"""Helpers for the dashboard / API tests: the real app on a real database, and pool data.

Kept out of conftest.py (shared with the game-server tests) so these tests own their setup.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.game.layout import ACT_DIM, LAYOUT_VERSION, OBS_DIM
from app.server.main import create_app
from app.settings import Settings

OPERATOR_TOKEN = "operator-secret-for-tests"
OPERATOR = {"Authorization": f"Bearer {OPERATOR_TOKEN}"}
SIM_VERSION = "test-sim"


def settings_for(tmp_path: Path, db_url: str, token: str | None = OPERATOR_TOKEN) -> Settings:
    return Settings(
        data_dir=tmp_path / "data", database_url=db_url, operator_token=token, max_players=8
    )


@contextmanager
def running_app(settings: Settings, **client_kwargs) -> Iterator[TestClient]:
    """The application with its start-up and shut-down hooks run, as uvicorn would."""
    with TestClient(create_app(settings), **client_kwargs) as client:
        yield client


def record_episode(
    pool, source: str, world: str, rewards: list[float], outcome: str, player_id=None
) -> int:
    """Store an episode with the given per-step rewards (observations are placeholders)."""
    n = len(rewards)
    episode = pool.start_episode(
        source,
        world,
        0,
        player_id=player_id,
        sim_version=SIM_VERSION,
        layout_version=LAYOUT_VERSION,
    )
    done = np.zeros(n, dtype=bool)
    done[-1] = outcome in ("arrived", "collided")
    pool.append_steps(
        episode,
        np.zeros((n, OBS_DIM), np.float32),
        np.zeros((n, ACT_DIM), np.float32),
        np.asarray(rewards, np.float32),
        np.zeros((n, OBS_DIM), np.float32),
        done,
        np.zeros(n, dtype=bool),
    )
    pool.end_episode(episode, outcome)
    return episode


def wait_for(predicate: Callable[[], object], timeout_s: float, what: str) -> object:
    """Poll until ``predicate()`` is truthy; fail with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
REQUIRE_BROWSER = os.environ.get("NAVCOACH_TEST_REQUIRE_BROWSER") == "1"


WEBGL_ARGS = ["--enable-unsafe-swiftshader"]
"""Software WebGL for viser's 3-D view (headless Chromium has no GPU here)."""


@contextmanager
def chromium_page(
    profile_dir: Path, width: int = 1280, height: int = 1400, webgl: bool = False
) -> Iterator:
    """A page of Debian's headless Chromium with a fresh profile; skips when it is missing
    (fails instead under NAVCOACH_TEST_REQUIRE_BROWSER=1). ``webgl``: for pages with a 3-D
    view."""
    if not CHROMIUM.exists():
        if REQUIRE_BROWSER:
            pytest.fail(f"NAVCOACH_TEST_REQUIRE_BROWSER=1 but {CHROMIUM} is missing")
        pytest.skip(f"headless Chromium is not installed ({CHROMIUM}); `make browser`")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile_dir),
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS + (WEBGL_ARGS if webgl else []),
            viewport={"width": width, "height": height},
        )
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


def open_game(page, base: str, name: str, ready: str = "mission", world: str = "cluttered"):
    """A new player named ``name`` opens the game page (as the landing page would leave
    them: token in localStorage); returns once ``window.navcoach[ready]`` is set."""
    from app.client.game_client import create_player

    player = create_player(base, name)
    page.goto(base + "/")
    page.evaluate("t => localStorage.setItem('navcoach.token', t)", player["token"])
    page.goto(f"{base}/game?world={world}")
    page.wait_for_function(f"window.navcoach && window.navcoach.{ready}", timeout=45_000)
    return player


def screenshot(page, name: str) -> Path:
    """A picture for people to look at; 90 s, not playwright's 30 s, because rasterising a
    live WebGL page on the CPU took longer than 30 s in session 29's loaded CI."""
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    page.screenshot(path=str(path), full_page=True, timeout=90_000)
    return path


QUICK_LEARNER = (
    "--episode-steps", "100",
    "--set", "hidden=32", "--set", "batch_size=64", "--set", "learning_starts=100",
    "--set", "heartbeat_s=0.3", "--set", "checkpoint_every=200", "--set", "eval_every=200",
    "--set", "eval_missions=2", "--set", "final_eval_missions=2", "--set", "selection_missions=2",
)  # fmt: skip
"""Learner arguments for runs that finish in seconds yet produce every metric and checkpoint."""


def quick_learners(app) -> None:
    """Make the app's supervisor start real learners with QUICK_LEARNER settings."""
    supervisor = app.state.supervisor
    supervisor.config = replace(supervisor.config, learner_args=QUICK_LEARNER)
