"""The real ``navcoach learn`` under the server's supervisor: a run finishes with metrics and
checkpoints, and a learner killed during a run is shown as failed while the server serves on."""

from __future__ import annotations

import os
import signal

import pytest

from tests.server.operate_support import (
    OPERATOR,
    quick_learners,
    running_app,
    settings_for,
    wait_for,
)

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 240


@pytest.fixture
def api(tmp_path, sqlite_url):
    with running_app(settings_for(tmp_path, sqlite_url)) as client:
        quick_learners(client.app)
        yield client


def run_state(api, run_id: int) -> dict:
    return api.get(f"/api/runs/{run_id}").json()


def test_a_supervised_run_finishes_with_metrics_and_checkpoints(api):
    start = {"world": "cluttered", "preset": "ddpgfd", "steps": 400, "seed": 3}
    run_id = api.post("/api/runs", json=start, headers=OPERATOR).json()["id"]
    run = wait_for(
        lambda: (r := run_state(api, run_id))["status"] in ("finished", "failed") and r,
        RUN_TIMEOUT_S,
        "the run to end",
    )
    assert run["status"] == "finished", run["message"]
    assert run["step"] == 400
    series = api.get(f"/api/runs/{run_id}/metrics").json()["series"]
    for name in ("reward_mean", "q_mean", "critic_loss", "actor_loss", "eval_arrivals"):
        assert series.get(name), f"no {name} points"
    checkpoints = api.get(f"/api/runs/{run_id}/checkpoints").json()
    assert [c["step"] for c in checkpoints] == [200, 400]
    assert all(c["eval_results"]["missions"] == 2 for c in checkpoints)
    (best,) = [c for c in checkpoints if c["best"]]
    card = api.get("/api/models/latest/card?world=cluttered").json()
    assert (card["run_id"], card["checkpoint_id"]) == (
        run_id,
        best["id"],
    )  # the best, not the newest
    assert card["final_eval"]["missions"] == 2 and best["final_eval"] == card["final_eval"]
    newest = api.get("/api/models/newest/card?world=cluttered").json()
    assert (newest["run_id"], newest["steps"]) == (run_id, 400)


def test_a_learner_killed_during_a_run_is_failed_and_the_server_serves_on(api):
    start = {"world": "corridor", "preset": "ddpg", "steps": 1_000_000, "seed": 1}
    run_id = api.post("/api/runs", json=start, headers=OPERATOR).json()["id"]
    running = wait_for(
        lambda: (r := run_state(api, run_id))["status"] == "running" and r["step"] > 0 and r,
        RUN_TIMEOUT_S,
        "the learner to report progress",
    )
    os.kill(running["pid"], signal.SIGKILL)
    run = wait_for(
        lambda: (r := run_state(api, run_id))["status"] != "running" and r,
        RUN_TIMEOUT_S,
        "the run to be marked",
    )
    assert run["status"] == "failed"
    assert "SIGKILL" in run["message"]
    assert api.get("/api/health").json()["status"] == "ok"
    assert api.get("/api/runs").status_code == 200
    assert api.post(f"/api/runs/{run_id}/stop", headers=OPERATOR).status_code == 409
