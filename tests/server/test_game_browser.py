"""A real headless Chromium plays: the game page loads offline (nothing from a CDN), viser's
client comes through the relay and is bound to the page's own world, holding W drives the
robot and releasing it stops it. A screenshot is saved under artifacts/."""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path

import pytest

from app.client.game_client import create_player
from tests.server.game_server import wait_for

CHROMIUM = Path("/usr/bin/chromium")
ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
REQUIRE = os.environ.get("NAVCOACH_TEST_REQUIRE_BROWSER") == "1"
CHROMIUM_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture
def episode_steps() -> int:
    return 200  # room to drive, stop and turn before the episode times out


@pytest.fixture
def browser_page(tmp_path):
    if not CHROMIUM.exists() or shutil.which("chromium") is None:
        if REQUIRE:
            pytest.fail("NAVCOACH_TEST_REQUIRE_BROWSER=1 but /usr/bin/chromium is missing")
        pytest.skip("headless Chromium is not installed (/usr/bin/chromium); `make browser`")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=str(CHROMIUM),
            headless=True,
            args=CHROMIUM_ARGS,
            viewport={"width": 900, "height": 560},
        )
        try:
            yield context.pages[0] if context.pages else context.new_page()
        finally:
            context.close()


def _pose(page) -> list[float]:
    return page.evaluate("(window.navcoach.state || window.navcoach.mission).pose")


def _steps(page) -> int:
    return page.evaluate("window.navcoach.state ? window.navcoach.state.step : 0")


def _settled(page, quiet_s: float = 0.5, timeout_s: float = 5.0) -> tuple[int, list[float]]:
    """(steps, pose) once no new state has arrived for ``quiet_s``."""
    deadline = time.monotonic() + timeout_s
    seen = (_steps(page), _pose(page))
    while time.monotonic() < deadline:
        time.sleep(quiet_s)
        now = (_steps(page), _pose(page))
        if now == seen:
            return now
        seen = now
    raise AssertionError("the robot kept moving after the key was released")


def _fresh_mission(page) -> tuple[int, list[float]]:
    """Start a new mission from the HUD (so a crash into an obstacle cannot end the test's
    driving early); returns (steps, pose) at its start."""
    seed = page.evaluate("window.navcoach.mission.seed")
    # a mission that ended (a crash) shows its result, whose own button starts the next one
    page.click("#next-mission" if page.is_visible("#result") else "#new-mission")
    page.wait_for_function(f"window.navcoach.mission.seed !== {seed}")
    return _steps(page), _pose(page)


def test_browser_drives_with_the_keyboard_and_stops_on_release(live, browser_page):
    base, app = live
    page = browser_page
    foreign = []
    local = (base, "blob:" + base, "data:")
    page.on("request", lambda r: None if r.url.startswith(local) else foreign.append(r.url))
    player = create_player(base, "<img src=x onerror=alert(1)>")
    page.goto(base + "/")
    page.evaluate("t => localStorage.setItem('navcoach.token', t)", player["token"])
    page.goto(base + "/game?world=cluttered")
    page.wait_for_function("window.navcoach && window.navcoach.mission", timeout=20_000)
    assert page.inner_text("#hud-player") == player["name"]  # shown as text, not markup
    assert "&lt;img" in page.inner_html("#hud-player")

    session_id = page.evaluate("window.navcoach.welcome.session")
    session = app.state.sessions.get(session_id)
    wait_for(lambda: session._views, timeout=30)  # viser's client came through the relay

    start = _pose(page)
    page.keyboard.down("KeyW")
    page.wait_for_function("window.navcoach.state && window.navcoach.state.step >= 5")
    moved = _pose(page)
    assert math.dist(start[:2], moved[:2]) > 0.05
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "game_page.png"))
    released_at = _steps(page)
    page.keyboard.up("KeyW")
    stopped_at = _settled(page)
    # It stops and stays stopped. How many steps land after the key-up depends on how busy the
    # machine is (Chromium renders WebGL in software here; CI once counted 8 while learners
    # ran): the server's 300 ms rule itself is test_game_protocol's
    # test_robot_stops_without_fresh_input, so this bound only catches a robot that keeps going.
    assert stopped_at[0] - released_at <= 20
    time.sleep(1.0)
    assert (_steps(page), _pose(page)) == stopped_at
    # The drive above may have ended in an obstacle (the mission is random, and a busy machine
    # lands more steps after the key-up); a fresh mission keeps the session and its schedule.
    stopped_at = _fresh_mission(page)

    page.keyboard.down("KeyA")  # A turns
    page.wait_for_function(
        f"window.navcoach.state && window.navcoach.state.step >= {stopped_at[0] + 6}"
    )
    page.keyboard.up("KeyA")
    assert abs(_pose(page)[2] - stopped_at[1][2]) > 0.05
    turned_at = _fresh_mission(page)

    # Keys pressed while the 3-D view has focus drive too (the page captures them inside the
    # iframe before viser's camera controls see them).
    page.frame_locator("#view").locator("canvas[data-engine]").click()
    page.keyboard.down("KeyW")
    page.wait_for_function(
        f"window.navcoach.state && window.navcoach.state.step >= {turned_at[0] + 3}"
    )
    page.keyboard.up("KeyW")
    assert math.dist(_settled(page)[1][:2], turned_at[1][:2]) > 0.02
    in_view = _fresh_mission(page)

    # The on-screen pad: holding the button drives, letting go stops.
    button = page.locator('#pad [data-dir="up"]')
    button.hover()
    page.mouse.down()
    page.wait_for_function(
        f"window.navcoach.state && window.navcoach.state.step >= {in_view[0] + 3}"
    )
    page.mouse.up()
    held = _settled(page)
    assert math.dist(held[1][:2], in_view[1][:2]) > 0.02
    time.sleep(0.6)
    assert (_steps(page), _pose(page)) == held
    assert foreign == []


def test_landing_page_names_the_player_and_remembers_them(live, browser_page):
    base, _ = live
    page = browser_page
    page.goto(base + "/")
    page.fill("#name", "<b>bold</b> & co")
    page.click("#name-form button[type=submit]")
    page.wait_for_selector("#welcome:not([hidden])")
    assert page.inner_text("#player-name") == "<b>bold</b> & co"
    page.reload()
    page.wait_for_selector("#welcome:not([hidden])")
    assert page.inner_text("#player-name") == "<b>bold</b> & co"
    page.click("#play")
    page.wait_for_url("**/game?world=*")
