"""Runs the paper's comparison from an empty pool: record demonstrations through the game's
websocket, train ``ddpg`` and ``ddpgfd`` on the same seeds, collect what the report needs.

Everything the experiment produces lives in its own data directory (pool, checkpoints, server
and learner logs), so it can be stopped with Ctrl-C and started again: recorded
demonstrations are kept, finished runs are skipped, and unfinished runs resume from their
last checkpoint through ``navcoach learn --run-id``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from app import launch
from app.experiment.report import BASELINE, COLLAPSE_METRICS, METHODS, RunRecord
from app.settings import Settings
from app.storage.checkpoint_ranking import candidates
from app.storage.models import CROWD_SOURCE
from app.storage.pool import Pool

DEMO_SOURCE = "scripted"


@dataclass(frozen=True)
class Method:
    """What one set of runs trains: a preset of the paper, or an ablation variant of one (the
    preset plus ``--set`` overrides), trained on the same seeds, budget and demonstrations."""

    name: str
    preset: str
    overrides: tuple[str, ...] = ()

    def describe(self) -> str:
        changes = ", ".join(f"`{o}`" for o in self.overrides) or "nothing else"
        return f"preset `{self.preset}` with {changes}"

    @property
    def uses_demos(self) -> bool:
        from app.learner.config import parse_override, preset_config

        return preset_config(self.preset, **dict(map(parse_override, self.overrides))).use_demos


DEFAULT_METHODS = tuple(Method(name, name) for name in METHODS)
NO_METHODS = "none"
"""``--methods none``: none of :data:`METHODS`, only the variants."""


def parse_methods(text: str) -> tuple[Method, ...]:
    """``ddpg,td3fd`` from the command line: a subset of :data:`METHODS`, ddpg included;
    ``none`` trains only the ``--variant`` ones (a comparison of variants on one recording,
    where ddpg's plateau is not needed: the page has no ddpg column and no ratios)."""
    if text.strip() == NO_METHODS:
        return ()
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = sorted(set(names) - set(METHODS))
    if unknown:
        raise ValueError(
            f"--methods: {', '.join(unknown)} unknown; choose from {', '.join(METHODS)}"
        )
    if BASELINE not in names:
        raise ValueError(
            f"--methods must include {BASELINE}: the others are measured against it "
            f"({NO_METHODS!r} trains only the variants)"
        )
    return tuple(m for m in DEFAULT_METHODS if m.name in names)


def parse_demos(text: str) -> str | int:
    """``--demos``: ``N`` scripted steps (an int), or ``crowd`` / ``crowd:MIX`` (the canonical
    mix text; ``crowd`` alone is the default mix)."""
    kind, sep, mix = text.partition(":")
    if kind.strip() == "crowd":
        from app.client.personas import DEFAULT_MIX, format_mix, parse_mix

        return format_mix(parse_mix(mix) if sep else DEFAULT_MIX)
    try:
        return int(text)
    except ValueError:
        raise ValueError(
            f"--demos expects N (scripted steps) or crowd[:NAME=SHARE,...], got {text!r}"
        ) from None


def parse_variant(text: str) -> Method:
    """``NAME=PRESET[,KEY=VALUE...]`` from the command line, checked against the config."""
    from app.learner.config import PRESETS, parse_override

    name, sep, rest = text.partition("=")
    preset, *overrides = rest.split(",") if rest else [""]
    name = name.strip()
    if not sep or not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"--variant expects NAME=PRESET[,KEY=VALUE...], got {text!r}")
    if name in METHODS:
        raise ValueError(f"--variant name {name!r} is taken by one of the methods {METHODS}")
    if preset not in PRESETS:
        raise ValueError(f"--variant {name}: preset must be one of {sorted(PRESETS)}")
    for override in overrides:
        parse_override(override)  # raises with the field's name
    return Method(name, preset, tuple(overrides))


@dataclass(frozen=True)
class ExperimentConfig:
    world: str
    seeds: int
    steps: int
    data_dir: Path
    demo_transitions: int = 1000
    """Demonstration steps to record first (the paper: about 1000 human steps)."""
    demo_clients: int = 4
    """Scripted players recording at once (each is paced at 0.1 s a step by the server)."""
    crowd_mix: str | None = None
    """Record the demonstrations with ``navcoach crowd`` players of this mix (canonical text,
    ``app.client.personas.format_mix``) instead of the scripted demonstrator; None: scripted."""
    excluded_personas: tuple[str, ...] = ()
    """Crowd personas an operator keeps out of training: once recorded, every player of
    them is excluded by moderation (their steps stay in the pool), as an operator who
    spotted the griefers would."""
    crowd_players: int = 10
    """Crowd players recording at once: ten, so every 10% share of a mix has a player. A
    recording ends mid-mission for each of them, so a small dose wants fewer: 1,000 steps
    by ten players are ten mission starts of 100 steps and not one arrival."""
    eval_every: int = 2500
    eval_missions: int = 20
    jobs: int = max(1, os.cpu_count() or 1)
    """Learner processes at once (each uses one torch thread)."""
    learner_overrides: tuple[str, ...] = ()
    """Extra ``--set KEY=VALUE`` for every run (changes the tag: a different experiment)."""
    variants: tuple[Method, ...] = ()
    """Ablations trained beside the methods (the tag stays: runs are shared)."""
    base_methods: tuple[Method, ...] = DEFAULT_METHODS
    """Which of :data:`DEFAULT_METHODS` to train: ddpg with any of them (the others are
    measured against its plateau), or none (only the variants)."""
    baseline_from: Path | None = None
    """Another experiment's data directory whose runs of the methods without demonstrations
    (ddpg, td3) this one reports instead of training them again. They learn the
    same from the same seed whatever demonstrations a pool holds (ddpg gave the same figures
    per seed in every pool of sessions 6-8: docs/results/README.md), and a crowd experiment
    needs a pool of its own, so without this every crowd mix or dose trains its baseline anew:
    3 of its 6 runs at 3 seeds."""
    train_seeds: tuple[int, ...] | None = None
    """Train only these seeds' runs this time (None: every seed). The page still reports
    every run of the experiment that has trained and names the others as not run: an
    experiment split over sessions or machines, or a control added for the seeds where a
    variant failed, without training the rest again."""
    status_every_s: float = 15.0

    @property
    def methods(self) -> tuple[Method, ...]:
        return self.base_methods + self.variants

    @property
    def demo_source(self) -> str:
        """The pool source of this experiment's demonstrations (its learners take only it)."""
        return CROWD_SOURCE if self.crowd_mix else DEMO_SOURCE

    @property
    def tag(self) -> str:
        """Identifies this experiment's runs in the pool, so a restart finds them again; a
        crowd experiment's names its mix, so its demonstration methods never share runs with
        a scripted one's."""
        return self._tag(self.crowd_mix)

    def tag_for(self, method: Method) -> str:
        """The tag of ``method``'s runs: a method without demonstrations (ddpg, td3) learns
        the same whoever recorded them, so its runs leave the mix out and a scripted and a
        crowd experiment in one pool share one baseline instead of training it twice."""
        return self.tag if method.uses_demos else self._tag(None)

    def _tag(self, crowd_mix: str | None) -> str:
        extra = ",".join(self.learner_overrides)
        crowd = f"/demos=crowd:{crowd_mix}" if crowd_mix else ""
        if crowd_mix and self.excluded_personas:
            crowd += "/excluded=" + "+".join(self.excluded_personas)
        return f"{self.world}/steps={self.steps}/eval={self.eval_every}{crowd}" + (
            f"/{extra}" if extra else ""
        )

    @property
    def name(self) -> str:
        """The results page's and figures' name: the world, plus the mix of a crowd one and
        its dose (each dose has a pool of its own; pages from before session 9 lack it)."""
        if not self.crowd_mix:
            return self.world
        name = f"{self.world}-crowd-" + self.crowd_mix.replace("=", "").replace(",", "-")
        name += f"-{self.demo_transitions}steps"
        return name + "".join(f"-without-{p}" for p in self.excluded_personas)

    def demo_text(self) -> str:
        """What recorded the demonstrations, for the results page."""
        if not self.crowd_mix:
            return (
                "scripted steps recorded through the game websocket (the stand-in for the "
                "paper's human players; labelled `scripted`)"
            )
        return (
            f"crowd steps recorded through the game websocket by `navcoach crowd` keyboard "
            f"players of the mix `{self.crowd_mix}`, {self.crowd_players} at once "
            "(labelled `crowd`)"
        ) + "".join(
            f"; every `{p}` player excluded from training by moderation (the steps stay stored)"
            for p in self.excluded_personas
        )

    @property
    def database_url(self) -> str:
        return f"sqlite:///{self.data_dir / 'navcoach.db'}"


def experiment_settings(config: ExperimentConfig) -> Settings:
    """The settings of this experiment's server and learners: its own data directory and
    pool; an operator token of its own unless the environment names one."""
    base = Settings.from_env()
    return dataclasses.replace(
        base,
        data_dir=config.data_dir,
        database_url=config.database_url,
        operator_token=base.operator_token or "experiment-" + os.urandom(8).hex(),
    )


def log(message: str) -> None:
    print(f"[{dt.datetime.now():%H:%M:%S}] {message}", file=sys.stderr, flush=True)


@dataclass
class Job:
    method: Method
    seed: int
    run_id: int
    proc: subprocess.Popen | None = None
    borrowed: bool = False
    """A run of the ``baseline_from`` pool: reported, never trained here."""

    @property
    def name(self) -> str:
        return f"{self.method.name} seed {self.seed} (run {self.run_id})"


def _runs_by_key(config: ExperimentConfig, pool: Pool) -> dict[tuple, dict]:
    """The pool's runs of this world by (experiment tag, method, seed)."""
    return {
        (
            r["config"].get("experiment"),
            r["config"].get("method", r["preset"]),
            r["config"].get("seed"),
        ): r
        for r in pool.list_runs()
        if r["world"] == config.world
    }


def find_or_create_runs(
    config: ExperimentConfig, pool: Pool, baseline_pool: Pool | None = None
) -> list[Job]:
    """One run per (method, seed); runs of an earlier start of the same experiment are reused
    (a variant added later trains beside the finished runs of the paper's methods). With
    ``baseline_pool`` (``config.baseline_from``), the methods without demonstrations are that
    pool's runs instead (an absent one is an error; one still training there is reported as
    it stands)."""
    from app.bench import source_commit
    from app.learner.learn_cmd import run_config

    existing = _runs_by_key(config, pool)
    borrowable = _runs_by_key(config, baseline_pool) if baseline_pool is not None else {}
    jobs = []
    for seed in range(config.seeds):
        for method in config.methods:
            key = (config.tag_for(method), method.name, seed)
            if baseline_pool is not None and not method.uses_demos:
                jobs.append(_borrowed(config, borrowable.get(key), method, seed))
                continue
            found = existing.get(key)
            if found is None:
                full = run_config(
                    method.preset,
                    _overrides(config, method),
                    config.steps,
                    seed,
                    (config.demo_source,),
                )
                full["experiment"] = config.tag_for(method)
                full["method"] = method.name
                full["commit"] = source_commit()  # the code this run trains with
                run_id = pool.create_run(config.world, method.preset, full, status="queued")
            else:
                _check_same_variant(found, method)
                run_id = found["id"]
            jobs.append(Job(method, seed, run_id))
    return jobs


def _borrowed(config: ExperimentConfig, run: dict | None, method: Method, seed: int) -> Job:
    where = f"--baseline-from {config.baseline_from}"
    if run is None:
        raise ValueError(
            f"{where} has no {method.name} seed {seed} run of this experiment "
            f"({config.tag_for(method)}); run the experiment there first"
        )
    if run["status"] != "finished":  # it may still be training there: report it as it stands
        log(
            f"{where}: its {method.name} seed {seed} run ({run['id']}) is {run['status']}; "
            "this page shows it as it stands (--report-only once it has finished)"
        )
    _check_same_variant(run, method)
    return Job(method, seed, run["id"], borrowed=True)


def _check_same_variant(run: dict, method: Method) -> None:
    """A variant name reused with other settings would mix two ablations in one curve."""
    from app.learner.config import parse_override

    stored = run["config"]["learner"]
    for key, value in map(parse_override, method.overrides):
        if stored.get(key) != value:
            raise ValueError(
                f"run {run['id']} of {method.name!r} has {key}={stored.get(key)!r}, not "
                f"{value!r}; give this variant another name"
            )


def _overrides(config: ExperimentConfig, method: Method) -> list[str]:
    return [
        f"eval_every={config.eval_every}",
        f"checkpoint_every={config.eval_every}",
        f"eval_missions={config.eval_missions}",
        "torch_threads=1",
        *config.learner_overrides,
        *method.overrides,
    ]


def train_all(config: ExperimentConfig, pool: Pool, jobs: list[Job]) -> None:
    """Run the unfinished jobs, ``config.jobs`` at a time, with a periodic status line.
    Ctrl-C asks every learner to stop cleanly (checkpoint saved) and re-raises."""
    jobs = [j for j in jobs if not j.borrowed]
    todo = [j for j in jobs if pool.get_run(j.run_id)["status"] != "finished"]
    if config.train_seeds is not None:
        todo = [j for j in todo if j.seed in config.train_seeds]
    running: list[Job] = []
    failed: list[str] = []
    last_status = 0.0
    signal.signal(signal.SIGTERM, _interrupt)  # kill / systemd / docker stop: as Ctrl-C
    try:
        while todo or running:
            while todo and len(running) < config.jobs:
                job = todo.pop(0)
                job.proc = _start_learner(config, job)
                running.append(job)
                log(f"started {job.name}")
            for job in list(running):
                code = job.proc.poll()
                if code is None:
                    continue
                running.remove(job)
                status = pool.get_run(job.run_id)["status"]
                log(f"{job.name} ended: {status}")
                if code != 0 or status != "finished":
                    failed.append(f"{job.name}: {status}")
            if time.monotonic() - last_status > config.status_every_s:
                last_status = time.monotonic()
                log(" | ".join(_status(pool, j) for j in jobs))
            time.sleep(1.0)
    except KeyboardInterrupt:
        log("stopping learners (they save a checkpoint; run the same command to resume)")
        for job in running:
            job.proc.send_signal(signal.SIGTERM)
        for job in running:
            job.proc.wait()
        raise
    if failed:
        raise RuntimeError("some runs did not finish: " + "; ".join(failed))


def _interrupt(signum, _frame) -> None:
    raise KeyboardInterrupt


def _start_learner(config: ExperimentConfig, job: Job) -> subprocess.Popen:
    argv = launch.learner_command(
        world=config.world,
        preset=job.method.preset,
        steps=config.steps,
        seed=job.seed,
        run_id=job.run_id,
        demo_sources=[config.demo_source],
        overrides=_overrides(config, job.method),
        quiet=True,
    )
    log = open(config.data_dir / f"learn-run-{job.run_id}.log", "ab")  # noqa: SIM115
    env = launch.child_env(experiment_settings(config), OMP_NUM_THREADS="1")
    return subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)


def _status(pool: Pool, job: Job) -> str:
    run = pool.get_run(job.run_id)
    return f"{job.method.name}/s{job.seed} {run['step']} {run['status']}"


def collect(pool: Pool, jobs: list[Job], baseline_pool: Pool | None = None) -> list[RunRecord]:
    """The report's input, read back from the pool (a borrowed run from ``baseline_pool``)."""
    return [_record(baseline_pool if job.borrowed else pool, job) for job in jobs]


def _record(pool: Pool, job: Job) -> RunRecord:
    """One run's curves, evaluations and served checkpoint, read back from ``pool``."""
    run = pool.get_run(job.run_id)
    started = dt.datetime.fromisoformat(run["created_at"])
    names = ["reward_mean", "actor_reward_mean", "guide_drives", "q_mean", "demo_fraction"]
    names += COLLAPSE_METRICS
    series = pool.metrics(job.run_id, names)
    evals, served, final = [], None, None
    checkpoints = pool.checkpoints(job.run_id)
    periodic = next(iter(candidates(checkpoints, 1)), None)
    for ck in checkpoints:
        if ck["best"]:
            served = {**(ck["eval_results"] or {}), "step": ck["step"]}
            final = ck["final_eval"]
        res = ck["eval_results"]
        if not res:
            continue
        # runs from before learners recorded their own seconds: time since creation
        since_created = (dt.datetime.fromisoformat(ck["created_at"]) - started).total_seconds()
        evals.append({**res, "step": ck["step"], "wall_s": res.get("trained_s", since_created)})
    return RunRecord(
        method=job.method.name,
        seed=job.seed,
        run_id=job.run_id,
        reward=series.get("reward_mean", []),
        actor_reward=series.get("actor_reward_mean", []) if "guide_drives" in series else None,
        q=series.get("q_mean", []),
        evals=evals,
        status=run["status"],
        commit=run["config"].get("commit"),
        demo_fraction=series.get("demo_fraction", []),
        served=served,
        final=final,
        periodic_choice=None
        if periodic is None or periodic["best"]
        else {"step": periodic["step"], "final_eval": periodic["final_eval"]},
        collapse={k: series[k] for k in COLLAPSE_METRICS if k in series},
    )
