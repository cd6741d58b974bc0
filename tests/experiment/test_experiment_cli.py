"""``navcoach experiment`` end to end at a tiny budget, in a subprocess as a user runs it:
scripted demos through a real game server, both methods trained, the results page written,
and a second start resumes (nothing retrained, demos not re-recorded)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from app.cli import main
from app.experiment.runner import (
    ExperimentConfig,
    collect,
    find_or_create_runs,
    parse_demos,
    parse_methods,
    parse_variant,
)
from app.storage.pool import Pool


@pytest.mark.slow
def test_tiny_experiment_writes_results_and_resumes(tmp_path):
    data, out = tmp_path / "exp", tmp_path / "results"
    argv = [
        sys.executable, "-m", "app.cli", "experiment", "--world", "cluttered",
        "--seeds", "1", "--steps", "400", "--eval-every", "200", "--demos", "150",
        "--jobs", "2", "--data-dir", str(data), "--out", str(out), "--methods", "ddpg,ddpgfd",
        "--set", "hidden=32", "--set", "batch_size=32", "--set", "learning_starts=100",
        "--set", "eval_missions=2", "--set", "heartbeat_s=0.5", "--set", "final_eval_missions=2",
        "--set", "selection_missions=2",
    ]  # fmt: skip
    first = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-3000:]
    text = (out / "cluttered.md").read_text()
    assert "| steps to reach ddpg's plateau" in text
    assert "Runs trained at: commit " in text and "did not record" not in text
    assert all(
        (out / f"cluttered_{k}.png").stat().st_size > 5_000 for k in ("reward", "q", "early")
    )
    assert "## Across seeds: median and 95% bootstrap interval" in text
    assert "served checkpoint, final evaluation (laser noise on): arrivals" in text

    pool = Pool.from_url(f"sqlite:///{data / 'navcoach.db'}")
    try:
        runs = pool.list_runs()
        assert sorted(r["preset"] for r in runs) == ["ddpg", "ddpgfd"]
        assert all(r["status"] == "finished" for r in runs)
        demos = pool.counts_by_source("cluttered")["scripted"]
        assert demos >= 150
        agent = pool.counts_by_source("cluttered")["agent"]
    finally:
        pool.close()

    # started again with a variant: the finished runs are reused, only the variant trains
    variant = ["--variant", "fd-pre=ddpgfd,demo_pretrain_updates=5"]
    again = subprocess.run(argv + variant, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "not recording" in again.stderr
    assert "started fd-pre seed 0" in again.stderr and "started ddpg " not in again.stderr
    pool = Pool.from_url(f"sqlite:///{data / 'navcoach.db'}")
    try:
        runs = pool.list_runs()
        assert len(runs) == 3
        assert pool.counts_by_source("cluttered")["agent"] == agent + 400
        (pre,) = [r for r in runs if r["config"].get("method") == "fd-pre"]
        assert pre["preset"] == "ddpgfd" and pre["config"]["learner"]["demo_pretrain_updates"] == 5
    finally:
        pool.close()
    assert (
        "| figure | ddpg | ddpgfd | fd-pre | target | met |" in (out / "cluttered.md").read_text()
    )

    # rewriting the page from the pool shows the command that made the figures
    (out / "cluttered.md").unlink()
    report = subprocess.run(
        argv + variant + ["--report-only"], capture_output=True, text=True, timeout=120
    )
    assert report.returncode == 0, report.stderr[-3000:]
    text = (out / "cluttered.md").read_text()
    assert "| figure | ddpg | ddpgfd | fd-pre | target | met |" in text
    assert "--variant fd-pre=ddpgfd,demo_pretrain_updates=5`" in text
    assert "--report-only" not in text

    # another experiment (a pool of its own) borrows the finished ddpg run instead of training it
    second = [a if a != str(data) else str(tmp_path / "exp2") for a in argv]
    borrow = subprocess.run(
        second + ["--baseline-from", str(data), "--out", str(tmp_path / "results2")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert borrow.returncode == 0, borrow.stderr[-3000:]
    assert "started ddpgfd seed 0" in borrow.stderr and "started ddpg " not in borrow.stderr
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'exp2' / 'navcoach.db'}")
    try:
        assert [r["preset"] for r in pool.list_runs()] == ["ddpgfd"]
    finally:
        pool.close()
    text = (tmp_path / "results2" / "cluttered.md").read_text()
    assert "Methods without demonstrations (ddpg, td3): not trained here; the runs of" in text
    assert "| steps to reach ddpg's plateau" in text


def _refused(argv: list[str], capsys) -> str:
    """``navcoach experiment ARGV`` in this process (the real parser and checks, without a
    subprocess's seconds of imports): it must exit with status 2; returns its stderr."""
    try:
        code = main(["experiment", *argv])
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    return err


def test_unknown_world_is_refused(tmp_path):
    """The one refusal run as a user runs it, in a subprocess: the exit status and message."""
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "experiment", "--world", "moon",
         "--data-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 2
    assert "--world must be one of" in result.stderr


@pytest.mark.parametrize(
    ("methods", "message"),
    [
        ("td3fd", "--methods must include ddpg"),
        ("ddpg,td4", "td4 unknown; choose from"),
        ("none", "give at least one --variant"),
    ],
)
def test_bad_methods_are_refused_with_the_valid_ones(tmp_path, methods, message, capsys):
    argv = ["--world", "cluttered", "--methods", methods, "--data-dir", str(tmp_path)]
    assert message in _refused(argv, capsys)


@pytest.mark.parametrize(
    ("demos", "message"),
    [
        (["--demos", "crowd:wizard=1"], "unknown persona 'wizard'"),
        (["--demos", "crowd:expert=0.5"], "sum to 0.5, not 1"),
        (["--demos", "lots"], "--demos expects N (scripted steps) or crowd"),
        (["--demos", "100", "--demo-steps", "50"], "--demo-steps goes with --demos crowd"),
        (["--demos", "crowd", "--demo-steps", "0"], "demo_transitions must be at least 1"),
        (["--demos", "100", "--exclude-persona", "griefer"], "goes with --demos crowd:MIX"),
        (["--demos", "100", "--crowd-players", "2"], "--crowd-players goes with --demos crowd"),
        (["--demos", "crowd", "--crowd-players", "0"], "crowd_players must be at least 1"),
        (["--demos", "crowd:expert=1", "--exclude-persona", "griefer"], "no such persona"),
    ],
)
def test_bad_demonstrations_are_refused(tmp_path, demos, message, capsys):
    argv = ["--world", "cluttered", *demos, "--data-dir", str(tmp_path)]
    assert message in _refused(argv, capsys)


@pytest.mark.parametrize(
    ("chosen", "message"),
    [("5", "--train-seeds 5: the seeds are 0 to 4"), ("2,x", "separated by commas, got '2,x'")],
)
def test_bad_train_seeds_are_refused(tmp_path, chosen, message, capsys):
    argv = ["--world", "cluttered", "--seeds", "5", "--train-seeds", chosen,
            "--data-dir", str(tmp_path)]  # fmt: skip
    assert message in _refused(argv, capsys)


def test_train_seeds_trains_only_those_and_the_page_command_leaves_them_out(tmp_path, monkeypatch):
    """A control added for the seeds where a variant failed: only its chosen seeds' learners
    start (the stand-in learner ends its run as a real one does); the rest stay unstarted."""
    from app.experiment import cli, runner

    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    started = []

    def learner(config, job):
        started.append(job.seed)
        pool.heartbeat(job.run_id, "finished", step=config.steps)
        return subprocess.Popen([sys.executable, "-c", "pass"])

    monkeypatch.setattr(runner, "_start_learner", learner)
    config = ExperimentConfig(
        "corridor", 5, 100, tmp_path, jobs=2, train_seeds=(3, 1), status_every_s=0.0,
        base_methods=(), variants=(parse_variant("near=td3fd-crowd"),),
    )  # fmt: skip
    try:
        runner.train_all(config, pool, find_or_create_runs(config, pool))
        assert sorted(started) == [1, 3]
        statuses = {r["config"]["seed"]: r["status"] for r in pool.list_runs()}
        assert statuses == {
            0: "queued",
            1: "finished",
            2: "queued",
            3: "finished",
            4: "queued",
        }
    finally:
        pool.close()
    argv = [
        "experiment",
        "--seeds",
        "5",
        "--train-seeds",
        "1,3",
        "--train-seeds=2",
        "--report-only",
    ]
    assert cli._page_command(argv) == ["experiment", "--seeds", "5"]


def test_a_crowd_experiment_is_kept_apart_from_a_scripted_one(tmp_path):
    scripted = ExperimentConfig("cluttered", 5, 25_000, tmp_path)
    crowd = ExperimentConfig("cluttered", 5, 25_000, tmp_path, crowd_mix=parse_demos("crowd"))
    assert crowd.crowd_mix == "expert=0.2,novice=0.4,reckless=0.2,jittery=0.1,griefer=0.1"
    assert (scripted.demo_source, crowd.demo_source) == ("scripted", "crowd")
    assert scripted.tag != crowd.tag and crowd.tag.endswith(f"/demos=crowd:{crowd.crowd_mix}")
    assert scripted.name == "cluttered"
    assert crowd.name == (
        "cluttered-crowd-expert0.2-novice0.4-reckless0.2-jittery0.1-griefer0.1-1000steps"
    )
    assert parse_demos("crowd:expert=1") == "expert=1" and parse_demos("700") == 700


def test_a_crowd_experiment_shares_the_baseline_but_not_the_demonstration_runs(tmp_path):
    pool = Pool.from_url(f"sqlite:///{tmp_path / 'navcoach.db'}")
    pool.upgrade()
    methods = parse_methods("ddpg,td3fd")
    scripted = ExperimentConfig("cluttered", 2, 25_000, tmp_path, base_methods=methods)
    crowd = dataclasses.replace(
        scripted,
        crowd_mix=parse_demos("crowd"),
        variants=(parse_variant("td3-solo=td3fd,use_demos=false"),),
    )
    first = {(j.method.name, j.seed): j.run_id for j in find_or_create_runs(scripted, pool)}
    second = {(j.method.name, j.seed): j.run_id for j in find_or_create_runs(crowd, pool)}
    for seed in range(2):
        assert second["ddpg", seed] == first["ddpg", seed]  # no demonstrations: one baseline
        assert second["td3fd", seed] != first["td3fd", seed]  # learns from other drivers
    assert len(set(second.values()) - set(first.values())) == 4  # td3fd and td3-solo, 2 seeds
    assert {r["status"] for r in pool.list_runs()} == {"queued"}  # no learner started yet
    runs = {r["id"]: r["config"]["experiment"] for r in pool.list_runs()}
    assert runs[second["td3-solo", 0]] == scripted.tag  # without demonstrations, as ddpg
    assert runs[second["td3fd", 0]] == crowd.tag
    # a restart of either finds the same runs again
    assert {(j.method.name, j.seed): j.run_id for j in find_or_create_runs(crowd, pool)} == second


def test_each_crowd_dose_gets_a_page_and_a_default_pool_of_its_own(tmp_path):
    one = ExperimentConfig("corridor", 3, 25_000, tmp_path, crowd_mix="expert=1")
    thirty = dataclasses.replace(one, demo_transitions=30_000)
    assert one.name == "corridor-crowd-expert1-1000steps"
    assert thirty.name == "corridor-crowd-expert1-30000steps"
    assert one.tag == thirty.tag  # so two doses must not share a pool (see baseline_from)


def _pool(path):
    path.mkdir()
    pool = Pool.from_url(f"sqlite:///{path / 'navcoach.db'}")
    pool.upgrade()
    return pool


def test_the_baseline_is_borrowed_from_another_pool(tmp_path, capsys):
    """With ``baseline_from``, ddpg's runs are the other pool's: none is created here, the
    report reads them there (one still training as it stands), an absent one is an error."""
    base, crowd_pool = _pool(tmp_path / "base"), _pool(tmp_path / "crowd")
    methods = parse_methods("ddpg,td3fd")
    first = ExperimentConfig("cluttered", 2, 25_000, tmp_path / "base", base_methods=methods)
    base_runs = {(j.method.name, j.seed): j.run_id for j in find_or_create_runs(first, base)}
    crowd = dataclasses.replace(
        first,
        data_dir=tmp_path / "crowd",
        crowd_mix="expert=1",
        baseline_from=tmp_path / "base",
    )
    base.heartbeat(base_runs["ddpg", 0], "finished", step=25_000)
    jobs = find_or_create_runs(crowd, crowd_pool, base)
    assert "its ddpg seed 1 run" in capsys.readouterr().err  # still training there: said so
    borrowed = {(j.method.name, j.seed): j.run_id for j in jobs if j.borrowed}
    assert borrowed == {("ddpg", 0): base_runs["ddpg", 0], ("ddpg", 1): base_runs["ddpg", 1]}
    assert [r["preset"] for r in crowd_pool.list_runs()] == ["td3fd", "td3fd"]
    records = collect(crowd_pool, jobs, base)
    assert [(r.method, r.status) for r in records if r.method == "ddpg"] == [
        ("ddpg", "finished"),
        ("ddpg", "queued"),
    ]
    # a third seed the other pool never ran
    with pytest.raises(ValueError, match="has no ddpg seed 2 run of this experiment"):
        find_or_create_runs(dataclasses.replace(crowd, seeds=3), crowd_pool, base)
    base.close()
    crowd_pool.close()


def test_a_baseline_from_a_folder_without_a_pool_is_refused(tmp_path, capsys):
    argv = ["--world", "cluttered", "--demos", "crowd:expert=1",
            "--baseline-from", str(tmp_path / "nothing"), "--data-dir", str(tmp_path / "exp")]  # fmt: skip
    assert "no other experiment's pool there" in _refused(argv, capsys)
    assert not (tmp_path / "exp").exists()  # refused before anything was written


@pytest.mark.slow
def test_crowd_demonstrations_are_recorded_through_the_websocket_then_trained_on(tmp_path):
    """A crowd of experts and griefers records about its budget of steps, the griefers are
    excluded by moderation, and the demonstration run samples only the experts' steps."""
    data, out = tmp_path / "exp", tmp_path / "results"
    argv = [
        sys.executable, "-m", "app.cli", "experiment", "--world", "cluttered",
        "--seeds", "1", "--steps", "200", "--eval-every", "200",
        "--demos", "crowd:expert=0.5,griefer=0.5", "--exclude-persona", "griefer",
        "--demo-steps", "150", "--crowd-players", "4", "--jobs", "2",
        "--data-dir", str(data), "--out", str(out),
        "--methods", "ddpg,ddpgfd", "--set", "hidden=32", "--set", "batch_size=32",
        "--set", "learning_starts=100", "--set", "eval_missions=1", "--set", "heartbeat_s=0.5",
        "--set", "final_eval_missions=1",
    ]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "The pool's crowd steps grew by" in done.stderr and "(equal)" in done.stderr
    text = (out / "cluttered-crowd-expert0.5-griefer0.5-150steps-without-griefer.md").read_text()
    assert "crowd steps recorded through the game websocket by `navcoach crowd`" in text
    assert "every `griefer` player excluded from training by moderation" in text
    assert not (out / "cluttered.md").exists()
    pool = Pool.from_url(f"sqlite:///{data / 'navcoach.db'}")
    try:
        counts = pool.counts_by_source("cluttered")
        # the budget, plus what was in flight when the four players left (a reaction each)
        assert 150 <= counts["crowd"] <= 150 + 4 * 10 and counts["scripted"] == 0
        personas = pool.crowd_personas("cluttered")
        griefers = {p for p, persona in personas.items() if persona == "griefer"}
        experts = set(personas) - griefers
        audit = pool.moderation_log(target="player")
        assert {e["target_id"] for e in audit} == griefers and experts
        assert {e["operator"] for e in audit} == {"navcoach experiment"}
        runs = pool.list_runs()
        assert all(r["config"]["demo_sources"] == ["crowd"] for r in runs)
        tags = {r["config"]["method"]: r["config"]["experiment"] for r in runs}
        assert "/demos=crowd:expert=0.5,griefer=0.5/excluded=griefer/" in tags["ddpgfd"]
        assert "/demos=" not in tags["ddpg"]  # no demonstrations: a baseline shared by all
        (fd,) = [r for r in runs if r["preset"] == "ddpgfd"]
        shares = [v for _, v in pool.metrics(fd["id"], ["demo_fraction"])["demo_fraction"]]
        assert max(shares) > 0  # the crowd's steps were sampled as demonstrations
        sampled = {p for c in pool.run_credit(fd["id"]) for p in c["players"]}
        assert sampled and sampled <= experts  # never a griefer's
    finally:
        pool.close()


@pytest.mark.slow
def test_sigterm_stops_the_learners_with_a_checkpoint(tmp_path):
    import signal
    import time

    import sqlalchemy

    data = tmp_path / "exp"
    argv = [
        sys.executable, "-m", "app.cli", "experiment", "--world", "cluttered",
        "--seeds", "1", "--steps", "100000", "--eval-every", "100000",
        "--jobs", "2", "--data-dir", str(data), "--out", str(tmp_path / "results"),
        "--methods", "ddpg,td3",
        "--set", "hidden=16", "--set", "batch_size=16", "--set", "learning_starts=50",
        "--set", "heartbeat_s=0.5",
    ]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(1)
            db = data / "navcoach.db"
            if not db.exists():
                continue
            pool = Pool.from_url(f"sqlite:///{db}")
            try:
                steps = [r["step"] for r in pool.list_runs() if r["status"] == "running"]
            except sqlalchemy.exc.OperationalError:  # the file exists, its schema not yet
                continue
            finally:
                pool.close()
            if len(steps) == 2 and min(steps) > 200:
                break
        assert proc.poll() is None, proc.stderr.read()[-3000:]
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "stopping learners" in err
    assert "no method here learns from demonstrations: nothing to record" in err
    pool = Pool.from_url(f"sqlite:///{data / 'navcoach.db'}")
    try:
        runs = pool.list_runs()
        assert {r["status"] for r in runs} == {"stopped"}
        assert all(pool.checkpoints(r["id"]) for r in runs)  # each saved where it stopped
    finally:
        pool.close()
