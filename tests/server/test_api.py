"""Every REST endpoint over the real application and database, error cases included."""

from __future__ import annotations

import pytest

from app.server.errors import INTERNAL_ERROR_MESSAGE
from tests.server.operate_support import (
    OPERATOR,
    OPERATOR_TOKEN,
    record_episode,
    running_app,
    settings_for,
)


@pytest.fixture
def api(tmp_path, db_url):
    with running_app(settings_for(tmp_path, db_url)) as client:
        yield client


@pytest.fixture
def pool(api):
    return api.app.state.pool


def test_health_reports_database(api):
    body = api.get("/api/health").json()
    assert body["status"] == "ok" and body["database"] is True


def test_leaderboard_ranks_human_players_per_world(api, pool):
    ada, bob = pool.create_player("ada"), pool.create_player("bob")
    record_episode(pool, "human", "cluttered", [1.0, 2.0, 3.0], "arrived", ada.id)
    record_episode(pool, "human", "cluttered", [10.0, -1.0], "collided", ada.id)
    record_episode(pool, "human", "cluttered", [4.0, 4.0, 4.0, 4.0], "arrived", bob.id)
    record_episode(pool, "human", "corridor", [50.0], "arrived", bob.id)
    record_episode(pool, "scripted", "cluttered", [99.0], "arrived")

    assert api.get("/api/leaderboard").json() == {"worlds": ["cluttered", "corridor"]}
    board = api.get("/api/leaderboard/cluttered").json()
    assert board["world"] == "cluttered"
    assert [(r["rank"], r["name"]) for r in board["rows"]] == [(1, "bob"), (2, "ada")]
    bob_row, ada_row = board["rows"]
    assert bob_row["best_return"] == pytest.approx(16.0) and bob_row["steps"] == 4
    assert (bob_row["goals"], bob_row["episodes"]) == (1, 1)
    assert ada_row["best_return"] == pytest.approx(9.0) and ada_row["steps"] == 2
    assert (ada_row["goals"], ada_row["episodes"]) == (1, 2)
    assert [r["name"] for r in api.get("/api/leaderboard/cluttered?limit=1").json()["rows"]] == [
        "bob"
    ]


def test_leaderboard_errors(api):
    missing = api.get("/api/leaderboard/atlantis")
    assert missing.status_code == 404 and "atlantis" in missing.json()["detail"]
    bad = api.get("/api/leaderboard/cluttered?limit=0")
    assert bad.status_code == 400 and "limit" in bad.json()["detail"]


def test_player_stats(api, pool):
    ada = pool.create_player("ada")
    record_episode(pool, "human", "cluttered", [1.0, 2.0], "arrived", ada.id)
    record_episode(pool, "human", "corridor", [-5.0], "collided", ada.id)
    body = api.get(f"/api/players/{ada.id}/stats").json()
    assert body["name"] == "ada"
    assert body["stats"]["episodes"] == 2 and body["stats"]["goals"] == 1
    assert body["stats"]["worlds"]["cluttered"]["best_return"] == pytest.approx(3.0)
    assert [e["world"] for e in body["history"]] == ["corridor", "cluttered"]
    assert api.get(f"/api/players/{ada.id}/stats?history=0").json()["history"] == []
    assert api.get("/api/players/999/stats").status_code == 404
    assert api.get("/api/players/ada/stats").status_code == 400


def test_pool_stats_by_source_and_world(api, pool):
    ada = pool.create_player("ada")
    record_episode(pool, "human", "cluttered", [1.0, 2.0, 3.0], "arrived", ada.id)
    record_episode(pool, "scripted", "corridor", [1.0, 1.0], "timeout")
    stats = api.get("/api/pool/stats?recent=1").json()
    assert stats["players"] == 1
    assert stats["total"]["transitions"]["human"] == 3
    assert stats["total"]["transitions"]["scripted"] == 2
    assert stats["worlds"]["cluttered"]["transitions"]["scripted"] == 0
    assert stats["worlds"]["corridor"]["episodes"]["scripted"] == 1
    assert [e["source"] for e in stats["recent_episodes"]] == ["scripted"]
    assert api.get("/api/pool/stats?recent=-1").status_code == 400


def test_runs_metrics_and_checkpoints(api, pool, tmp_path):
    run = pool.create_run("cluttered", "ddpgfd", {"steps": 100})
    pool.heartbeat(run, "running", step=30, message="training", pid=12345)
    for step, reward in [(10, 1.0), (20, 3.0), (30, 5.0)]:
        pool.add_metrics(run, step, {"reward": reward, "critic_loss": 10.0 / step})
    ckpt = pool.add_checkpoint(run, 30, str(tmp_path / "c.pt"), {"arrivals": 3, "collisions": 1})

    runs = api.get("/api/runs").json()
    assert [(r["id"], r["status"], r["step"]) for r in runs] == [(run, "running", 30)]
    assert api.get(f"/api/runs/{run}").json()["message"] == "training"

    series = api.get(f"/api/runs/{run}/metrics").json()["series"]
    assert series["reward"] == [[10, 1.0], [20, 3.0], [30, 5.0]]
    only = api.get(f"/api/runs/{run}/metrics?names=critic_loss&after_step=10").json()["series"]
    assert list(only) == ["critic_loss"] and [p[0] for p in only["critic_loss"]] == [20, 30]
    windowed = api.get(f"/api/runs/{run}/metrics?names=reward&window=20").json()["series"]
    assert windowed["reward"] == [[10, 1.0], [20, 2.0], [30, 4.0]]
    tail = api.get(f"/api/runs/{run}/metrics?names=reward&window=20&after_step=20").json()
    assert tail["series"]["reward"] == [[30, 4.0]]

    (checkpoint,) = api.get(f"/api/runs/{run}/checkpoints").json()
    assert checkpoint["id"] == ckpt and checkpoint["eval_results"]["collisions"] == 1
    assert checkpoint["downloads"]["onnx"].endswith(f"/checkpoints/{ckpt}/actor?format=onnx")


@pytest.mark.parametrize(
    "path",
    ["/api/runs/999", "/api/runs/999/metrics", "/api/runs/999/checkpoints",
     "/api/runs/999/checkpoints/1/actor", "/api/runs/999/checkpoints/1/card"],
)  # fmt: skip
def test_unknown_run_is_404(api, path):
    response = api.get(path)
    assert response.status_code == 404 and "999" in response.json()["detail"]


def test_unknown_checkpoint_and_bad_parameters(api, pool):
    run = pool.create_run("cluttered", "ddpg", {})
    assert api.get(f"/api/runs/{run}/checkpoints/77/actor").status_code == 404
    bad_format = api.get(f"/api/runs/{run}/checkpoints/77/actor?format=pickle")
    assert bad_format.status_code == 400 and "format" in bad_format.json()["detail"]
    assert api.get(f"/api/runs/{run}/metrics?window=-1").status_code == 400
    assert api.get("/api/runs/abc").status_code == 400


def test_models_latest_without_any_checkpoint_is_404(api):
    assert api.get("/api/models/latest").status_code == 404
    assert api.get("/api/models/latest/card?world=corridor").status_code == 404
    unknown_world = api.get("/api/models/latest?world=atlantis")
    assert unknown_world.status_code == 400 and "atlantis" in unknown_world.json()["detail"]


START = {"world": "cluttered", "preset": "ddpg", "steps": 100, "seed": 1}


def test_operator_actions_need_the_token(api, pool):
    missing = api.post("/api/runs", json=START)
    assert missing.status_code == 401 and missing.headers["www-authenticate"] == "Bearer"
    wrong = api.post("/api/runs", json=START, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 403
    run = pool.create_run("cluttered", "ddpg", {})
    assert api.post(f"/api/runs/{run}/stop").status_code == 401
    assert api.get("/api/operator/check").status_code == 401
    assert api.get("/api/operator/check", headers={"Authorization": "Basic x"}).status_code == 401
    assert api.get("/api/operator/check", headers=OPERATOR).json() == {"operator": True}
    assert pool.list_runs()[0]["status"] == "starting"  # nothing was started or stopped


@pytest.mark.parametrize(
    ("change", "field"),
    [({"preset": "ppo"}, "preset"), ({"steps": 0}, "steps"), ({"world": "atlantis"}, "atlantis"),
     ({"seed": -1}, "seed"), ({"demo_sources": ["agent"]}, "demo_sources")],
)  # fmt: skip
def test_start_run_refuses_bad_parameters(api, pool, change, field):
    response = api.post("/api/runs", json={**START, **change}, headers=OPERATOR)
    assert response.status_code == 400 and field in response.json()["detail"]
    assert pool.list_runs() == []


def test_stop_errors(api, pool):
    assert api.post("/api/runs/999/stop", headers=OPERATOR).status_code == 404
    run = pool.create_run("cluttered", "ddpg", {})
    pool.heartbeat(run, "finished")
    conflict = api.post(f"/api/runs/{run}/stop", headers=OPERATOR)
    assert conflict.status_code == 409 and "finished" in conflict.json()["detail"]


def test_unexpected_error_is_json_without_trace(tmp_path, sqlite_url):
    with running_app(settings_for(tmp_path, sqlite_url), raise_server_exceptions=False) as client:

        def broken():
            raise RuntimeError("secret internals")

        client.app.state.pool.list_runs = broken
        response = client.get("/api/runs")
    assert response.status_code == 500
    assert response.json() == {"detail": INTERNAL_ERROR_MESSAGE}
    assert "secret" not in response.text and "Traceback" not in response.text


def test_generated_operator_token_is_printed_once_and_stored_hashed(tmp_path, sqlite_url, capfd):
    settings = settings_for(tmp_path, sqlite_url, token=None)
    with running_app(settings) as client:
        printed = capfd.readouterr().err
        token = printed.rsplit(":", 1)[1].strip()
        assert client.get(
            "/api/operator/check", headers={"Authorization": f"Bearer {token}"}
        ).is_success
    stored = (settings.data_dir / "operator_token.hash").read_text()
    assert token not in stored and stored.startswith("scrypt$")
    with running_app(settings) as client:
        assert "operator token" not in capfd.readouterr().err
        assert client.get(
            "/api/operator/check", headers={"Authorization": f"Bearer {token}"}
        ).is_success


def test_configured_token_replaces_a_stored_one(tmp_path, sqlite_url):
    with running_app(settings_for(tmp_path, sqlite_url, token="first")):
        pass
    with running_app(settings_for(tmp_path, sqlite_url)) as client:
        assert client.get("/api/operator/check", headers=OPERATOR).is_success
        old = client.get("/api/operator/check", headers={"Authorization": "Bearer first"})
        assert old.status_code == 403
    assert OPERATOR_TOKEN not in (tmp_path / "data" / "operator_token.hash").read_text()


def test_pages_and_assets(api):
    for path in ("/dashboard", "/leaderboard"):
        page = api.get(path)
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "drawChart" in api.get("/ui/plot.js").text
    assert api.get("/ui/secrets.txt").status_code == 404


def test_openapi_docs_page_needs_no_cdn(api):
    page = api.get("/docs")
    assert page.status_code == 200 and "/openapi.json" in page.text
    assert "http://" not in page.text and "https://" not in page.text
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css", "favicon.png"):
        assert api.get(f"/docs-assets/{asset}").status_code == 200
    assert api.get("/docs-assets/secret").status_code == 404
    spec = api.get("/openapi.json").json()
    assert {"/api/runs", "/api/models/latest", "/api/leaderboard/{world}"} <= set(spec["paths"])
    start = spec["paths"]["/api/runs"]["post"]
    assert start["security"] and "400" in start["responses"] and "422" not in start["responses"]


def test_unknown_tokens_are_checked_one_at_a_time(api):
    auth = api.app.state.operator_auth
    assert api.get("/api/operator/check", headers=OPERATOR).is_success  # now remembered
    with auth._verifying:  # a guess is being checked right now
        busy = api.get("/api/operator/check", headers={"Authorization": "Bearer guess"})
        assert busy.status_code == 429 and busy.headers["retry-after"] == "1"
        assert api.get("/api/operator/check", headers=OPERATOR).is_success
    assert (
        api.get("/api/operator/check", headers={"Authorization": "Bearer guess"}).status_code == 403
    )
