"""The learner supervisor with a stand-in learner process: how each kind of ending is shown.

The stand-in speaks to the pool exactly as ``navcoach learn`` does (heartbeats, metrics) but
takes a second, so every ending (finished, crashed, killed, stopped, gone while the server
was down) is tested in a few seconds. The real learner is exercised in test_dashboard_learner.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys

import pytest

from app.learner.supervisor import RunNotActive, RunRequest, Supervisor, SupervisorConfig
from app.storage.records import PoolError
from tests.server.operate_support import OPERATOR, running_app, settings_for, wait_for

STAND_IN = """
import signal, sys, time
from app.storage.pool import Pool
_, _, url, run_id, mode = sys.argv
run_id = int(run_id)
pool = Pool.from_url(url)
if mode == "stubborn":
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
pool.heartbeat(run_id, "running", step=0, message="training")
pool.add_metrics(run_id, 1, {"reward": 1.0})
if mode == "finish":
    pool.heartbeat(run_id, "finished", step=1, message="done")
elif mode == "crash":
    print("progress line\\n" * 500, file=sys.stderr)
    print("ValueError: the replay buffer is on fire", file=sys.stderr)
    sys.exit(3)
elif mode == "quiet":
    sys.exit(0)
else:
    while True:
        time.sleep(0.05)
"""
FAST = SupervisorConfig(poll_interval_s=0.05, stop_grace_s=0.5)
REQUEST = RunRequest(world="cluttered", preset="ddpg", steps=10)
TIMEOUT_S = 30


def stand_in(mode: str):
    def command(run_id, request, settings, extra=()):
        return [sys.executable, "-c", STAND_IN, "learn", settings.database_url, str(run_id), mode]

    return command


@pytest.fixture
def pool(sqlite_url):
    """SQLite only: the supervisor's logic does not depend on the backend (test_api covers both)."""
    from app.storage.pool import Pool

    pool = Pool.from_url(sqlite_url)
    pool.upgrade()
    yield pool
    pool.close()


@pytest.fixture
def make_supervisor(tmp_path, pool):
    made: list[Supervisor] = []

    def make(mode: str = "hang", config: SupervisorConfig = FAST) -> Supervisor:
        settings = settings_for(tmp_path, pool.url)
        supervisor = Supervisor(pool, settings, config, command=stand_in(mode))
        supervisor.start_watching()
        made.append(supervisor)
        return supervisor

    yield make
    for supervisor in made:
        for run_id in supervisor.supervised():
            with contextlib.suppress(RunNotActive):
                supervisor.stop(run_id)
        wait_for(lambda s=supervisor: not s.supervised(), TIMEOUT_S, "stand-ins to stop")
        supervisor.close()


def ended(pool, run_id: int) -> dict | None:
    run = pool.get_run(run_id)
    return run if run["status"] in ("finished", "stopped", "failed") else None


def test_a_learner_that_reports_finished_stays_finished(make_supervisor, pool):
    run_id = make_supervisor("finish").start(REQUEST)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert (run["status"], run["message"]) == ("finished", "done")
    assert run["config"]["steps"] == 10 and run["pid"] > 0


def test_a_crash_is_failed_with_exit_code_and_log_tail(make_supervisor, pool):
    run_id = make_supervisor("crash").start(REQUEST)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert run["status"] == "failed"
    assert "exited with code 3" in run["message"]
    assert run["message"].rstrip().endswith("ValueError: the replay buffer is on fire")


def test_exiting_without_a_final_status_is_a_failure(make_supervisor, pool):
    run_id = make_supervisor("quiet").start(REQUEST)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert run["status"] == "failed" and "without reporting" in run["message"]


def test_a_killed_learner_is_failed_with_the_signal(make_supervisor, pool):
    supervisor = make_supervisor("hang")
    run_id = supervisor.start(REQUEST)
    wait_for(lambda: pool.get_run(run_id)["status"] == "running", TIMEOUT_S, "running")
    subprocess.run(["kill", "-KILL", str(pool.get_run(run_id)["pid"])], check=True)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert run["status"] == "failed" and "SIGKILL" in run["message"]
    assert supervisor.supervised() == []


def test_stop_ends_as_stopped(make_supervisor, pool):
    supervisor = make_supervisor("hang")
    run_id = supervisor.start(REQUEST)
    wait_for(lambda: pool.get_run(run_id)["status"] == "running", TIMEOUT_S, "running")
    supervisor.stop(run_id)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert (run["status"], run["message"]) == ("stopped", "stopped by the operator")
    with pytest.raises(RunNotActive, match="stopped"):
        supervisor.stop(run_id)


def test_stop_escalates_to_sigkill_when_sigterm_is_ignored(make_supervisor, pool):
    supervisor = make_supervisor("stubborn")
    run_id = supervisor.start(REQUEST)
    wait_for(lambda: pool.get_run(run_id)["status"] == "running", TIMEOUT_S, "running")
    supervisor.stop(run_id)
    run = wait_for(lambda: ended(pool, run_id), TIMEOUT_S, "the run to end")
    assert run["status"] == "stopped"


def test_restart_adopts_live_learners_and_fails_dead_ones(make_supervisor, pool, tmp_path):
    here = {"host": socket.gethostname()}
    dead = pool.create_run("cluttered", "ddpg", here)
    pool.heartbeat(dead, "running", pid=2**22 + 1)  # above Linux's largest pid_max: never alive
    alive = pool.create_run("cluttered", "ddpg", here)
    settings = settings_for(tmp_path, pool.url)
    proc = subprocess.Popen(stand_in("hang")(alive, REQUEST, settings))
    try:
        pool.heartbeat(alive, "running", pid=proc.pid)
        supervisor = make_supervisor("hang")
        supervisor.recover()
        assert pool.get_run(dead)["status"] == "failed"
        assert "gone when the server started" in pool.get_run(dead)["message"]
        assert supervisor.supervised() == [alive]
        assert pool.get_run(alive)["status"] == "running"
        proc.kill()
        proc.wait()
        run = wait_for(lambda: ended(pool, alive), TIMEOUT_S, "the adopted run to end")
        assert run["status"] == "failed" and "disappeared" in run["message"]
    finally:
        proc.kill()
        proc.wait()


def test_runs_of_other_hosts_fail_only_when_their_heartbeat_is_stale(pool, tmp_path):
    run_id = pool.create_run("cluttered", "ddpg", {"host": "elsewhere"})
    pool.heartbeat(run_id, "running", pid=1)
    settings = settings_for(tmp_path, pool.url)
    Supervisor(pool, settings, SupervisorConfig(stale_after_s=3600)).recover()
    assert pool.get_run(run_id)["status"] == "running"
    Supervisor(pool, settings, SupervisorConfig(stale_after_s=0)).recover()
    run = pool.get_run(run_id)
    assert run["status"] == "failed" and "elsewhere" in run["message"]


def test_a_queued_run_is_left_alone_by_a_starting_server(pool, tmp_path):
    """An experiment makes its runs ahead of their learners; a dashboard started on its pool
    meanwhile must not fail them for the heartbeat they do not owe yet."""
    queued = pool.create_run("cluttered", "ddpg", {}, status="queued")
    stale = pool.create_run("cluttered", "ddpg", {})  # 'starting' and silent: its learner died
    Supervisor(pool, settings_for(tmp_path, pool.url), SupervisorConfig(stale_after_s=0)).recover()
    assert pool.get_run(queued)["status"] == "queued"
    assert pool.get_run(stale)["status"] == "failed"
    with pytest.raises(PoolError, match="status"):
        pool.create_run("cluttered", "ddpg", {}, status="finished")


def test_killed_learner_through_the_api_while_the_server_keeps_serving(tmp_path, db_url):
    with running_app(settings_for(tmp_path, db_url)) as api:
        api.app.state.supervisor.command = stand_in("hang")
        start = {"world": "corridor", "preset": "ddpgfd", "steps": 50, "demo_sources": ["human"]}
        created = api.post("/api/runs", json=start, headers=OPERATOR)
        assert created.status_code == 201, created.text
        run_id = created.json()["id"]
        wait_for(
            lambda: api.get(f"/api/runs/{run_id}").json()["status"] == "running",
            TIMEOUT_S,
            "the run to report running",
        )
        subprocess.run(["kill", "-KILL", str(api.get(f"/api/runs/{run_id}").json()["pid"])])
        run = wait_for(
            lambda: (r := api.get(f"/api/runs/{run_id}").json())["status"] == "failed" and r,
            TIMEOUT_S,
            "the run to be shown as failed",
        )
        assert "SIGKILL" in run["message"]
        assert api.get("/api/health").json()["status"] == "ok"
        again = api.post("/api/runs", json=start, headers=OPERATOR)
        assert again.status_code == 201
        stopped = api.post(f"/api/runs/{again.json()['id']}/stop", headers=OPERATOR)
        assert stopped.status_code == 200
        wait_for(
            lambda: api.get(f"/api/runs/{again.json()['id']}").json()["status"] == "stopped",
            TIMEOUT_S,
            "the second run to stop",
        )


def test_a_restarted_server_adopts_live_learners_and_fails_dead_ones(tmp_path, sqlite_url):
    settings = settings_for(tmp_path, sqlite_url)
    start = {"world": "cluttered", "preset": "ddpg", "steps": 50}
    with running_app(settings) as api:
        api.app.state.supervisor.command = stand_in("hang")
        live, dead = (
            api.post("/api/runs", json=start, headers=OPERATOR).json()["id"] for _ in "ab"
        )
        for run_id in (live, dead):
            wait_for(
                lambda r=run_id: api.get(f"/api/runs/{r}").json()["status"] == "running",
                TIMEOUT_S,
                f"run {run_id} to run",
            )
        pids = {r: api.get(f"/api/runs/{r}").json()["pid"] for r in (live, dead)}
    # the server is down; its learners are not (they run in their own session)
    subprocess.run(["kill", "-KILL", str(pids[dead])], check=True)
    with running_app(settings) as api:
        gone = api.get(f"/api/runs/{dead}").json()
        assert gone["status"] == "failed" and "gone when the server started" in gone["message"]
        assert api.get(f"/api/runs/{live}").json()["status"] == "running"
        assert api.app.state.supervisor.supervised() == [live]
        assert api.post(f"/api/runs/{live}/stop", headers=OPERATOR).status_code == 200
        stopped = wait_for(
            lambda: (r := api.get(f"/api/runs/{live}").json())["status"] != "running" and r,
            TIMEOUT_S,
            "the adopted run to stop",
        )
        assert stopped["status"] == "stopped"
