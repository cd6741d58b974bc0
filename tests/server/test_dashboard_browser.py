"""Headless Chromium on the operator dashboard with real learners: sign in, start a ddpgfd and
a ddpg run from the form, watch the plots fill while they train (both runs overlaid), find
the checkpoints with their evaluations and download links, stop a run. Screenshot in
artifacts/dashboard.png."""

from __future__ import annotations

import pytest

from app.learner.config import PRESETS
from tests.server.game_server import running_server
from tests.server.operate_support import (
    chromium_page,
    quick_learners,
    screenshot,
    wait_for,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

TOKEN = "test-operator-token"
"""The operator token of tests.server.game_server.running_server."""
RUN_TIMEOUT_S = 300
PAGE_TIMEOUT_MS = 20_000
CHARTS = 9


def start_run(page, preset: str, steps: int) -> None:
    page.select_option("#world", "cluttered")
    page.select_option("#preset", preset)
    page.fill("#steps", str(steps))
    page.click("#start-form button[type=submit]")


def listed(page, run_id: int) -> bool:
    """The run is in the runs table; an error shown by the page fails at once."""
    error = page.inner_text("#start-error")
    assert not error, error
    state = page.inner_text("#plot-state")
    assert "failed" not in state, state
    return run_status(page, run_id) is not None


def run_status(page, run_id: int) -> str | None:
    row = page.locator(f"#runs tbody tr[data-run-id='{run_id}']")
    return row.get_attribute("data-status") if row.count() else None


def points(page, chart: int) -> int:
    return int(page.get_attribute(f"#chart-{chart}", "data-points") or 0)


def test_dashboard_shows_live_overlaid_plots_of_two_runs(tmp_path):
    with (
        running_server(tmp_path / "server") as (base, app),
        chromium_page(tmp_path / "profile") as page,
    ):
        quick_learners(app)
        page.goto(f"{base}/dashboard")
        page.fill("#token", TOKEN)
        page.click("#login-form button[type=submit]")
        page.locator("#login-state", has_text="signed in as operator").wait_for(
            timeout=PAGE_TIMEOUT_MS
        )

        start_run(page, "ddpgfd", 1200)
        wait_for(lambda: listed(page, 1), 30, "run 1 in the table")
        start_run(page, "ddpg", 400)
        wait_for(lambda: listed(page, 2), 30, "run 2 in the table")

        # live: the reward plot has points while run 1 is still training
        wait_for(
            lambda: run_status(page, 1) == "running" and points(page, 0) > 0,
            RUN_TIMEOUT_S,
            "reward points while run 1 trains",
        )
        wait_for(
            lambda: run_status(page, 1) == run_status(page, 2) == "finished",
            RUN_TIMEOUT_S,
            "both runs to finish",
        )
        pool = app.state.pool
        expected = {
            chart: sum(len(pool.metrics(run, [name]).get(name, [])) for run in (1, 2))
            for chart, name in [(0, "reward_mean"), (2, "critic_loss"), (3, "actor_loss")]
        }
        wait_for(
            lambda: all(points(page, c) == n for c, n in expected.items()),
            30,
            f"charts to show every stored point {expected}",
        )
        for chart in range(CHARTS):  # overlaid: every chart draws both runs
            series = page.get_attribute(f"#chart-{chart}", "data-series")
            assert "run 1 ddpgfd" in series and "run 2 ddpg" in series, series
        assert all(points(page, c) > 0 for c in range(CHARTS - 1)), [
            points(page, c) for c in range(CHARTS)
        ]

        checkpoints = page.locator("#checkpoints tbody tr")
        wait_for(lambda: checkpoints.count() == 6 + 2, 30, "checkpoints of both runs")
        onnx = page.locator("#checkpoints a", has_text="onnx").first.get_attribute("href")
        download = page.request.get(f"{base}{onnx}")
        assert download.status == 200 and "x-model-card" in download.headers
        assert "arrivals" in checkpoints.first.inner_text()
        best = page.locator("#checkpoints tbody tr.best")
        wait_for(lambda: best.count() == 2, 30, "each finished run's chosen checkpoint marked")
        wait_for(lambda: "laser noise on" in best.first.inner_text(), 30, "final evaluations")
        assert "★ best of run" in best.first.inner_text()
        card = page.locator("#latest-actor a", has_text="card").get_attribute("href")
        assert card == "/api/models/best/card?world=cluttered"
        served = page.request.get(f"{base}{card}").json()
        assert served["world"] == "cluttered" and served["final_eval"]["missions"] == 2
        why = page.locator("#best-why").inner_text()
        assert f"step {served['steps']}" in why and "chosen by its run's selection round" in why
        assert "then its final evaluation" in why
        options = page.locator("#preset option").all_inner_texts()
        assert set(options) == set(PRESETS)
        assert "is preselected" in page.locator("#preset-why").inner_text()
        page.locator("#pool-summary", has_text="transitions").wait_for(timeout=PAGE_TIMEOUT_MS)
        screenshot(page, "dashboard.png")

        start_run(page, "ddpg", 1_000_000)
        wait_for(lambda: run_status(page, 3) == "running", RUN_TIMEOUT_S, "run 3 to train")
        page.locator("#runs tbody tr[data-run-id='3'] button", has_text="stop").click()
        wait_for(lambda: run_status(page, 3) == "stopped", RUN_TIMEOUT_S, "run 3 to stop")


def test_api_docs_render_offline(tmp_path):
    """/docs draws every operation with every request off the server refused."""
    with (
        running_server(tmp_path / "server") as (base, app),
        chromium_page(tmp_path / "profile", height=900) as page,
    ):
        outside: list[str] = []

        def only_local(route) -> None:
            if route.request.url.startswith(base):
                route.continue_()
            else:
                outside.append(route.request.url)
                route.abort()

        page.route("**/*", only_local)
        page.goto(f"{base}/docs")
        page.locator(".opblock-summary-path", has_text="/api/runs/{run_id}/metrics").wait_for(
            timeout=PAGE_TIMEOUT_MS
        )
        operations = sum(len(methods) for methods in app.openapi()["paths"].values())
        assert page.locator(".opblock").count() == operations
        assert outside == []
        screenshot(page, "api-docs.png")
