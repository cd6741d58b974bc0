"""Small real data for learner tests: scripted demonstrations stored in a real pool."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from app.game import SIM_VERSION
from app.game.config import EnvConfig
from app.game.demonstrator import ScriptedDemonstrator
from app.game.env import NavEnv
from app.game.layout import LAYOUT_VERSION
from app.game.reward import COMPONENTS
from app.learner.config import preset_config

SHORT_ENV = replace(EnvConfig(), max_steps=40)
SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def run_script(name: str, *args) -> subprocess.CompletedProcess:
    """``scripts/NAME ARGS`` in a subprocess of this Python, as a user runs it."""
    return subprocess.run(
        [sys.executable, str(SCRIPTS / name), *map(str, args)],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip


def tiny_config(preset: str = "ddpgfd", **overrides):
    values = dict(
        hidden=32,
        batch_size=32,
        buffer_size=5000,
        learning_starts=32,
        updates_per_step=0.5,
        checkpoint_every=60,
        eval_every=120,
        eval_missions=1,
        final_eval_missions=2,
        selection_missions=2,
        heartbeat_s=0.2,
        pool_poll_s=0.1,
        flush_steps=16,
    )
    return preset_config(preset, **{**values, **overrides})


def store_scripted_episode(
    pool,
    world: str = "cluttered",
    seed: int = 0,
    env_config: EnvConfig = SHORT_ENV,
    player_id: int | None = None,
    source: str = "scripted",
    *,
    trace: bool = False,
    end: bool = True,
) -> int:
    """One scripted-demonstrator episode into the pool (under ``source``; driven for
    ``player_id``, as ``navcoach bot`` does, when given); returns its number of steps. With
    ``trace`` it also stores each step's pose and reward terms, as the game does; without
    ``end`` the episode stays open, as one still being played."""
    env = NavEnv(world, env_config)
    demo = ScriptedDemonstrator()
    obs, _ = env.reset(seed=seed)
    demo.reset()
    steps, poses, terms = [], [], []
    done = False
    while not done:
        action = demo.act(obs)
        nxt, reward, term, trunc, info = env.step(action)
        steps.append((obs, np.asarray(action, np.float32), reward, nxt, term, trunc))
        poses.append(info["pose"])
        terms.append([info["reward_components"][name] for name in COMPONENTS])
        obs, done = nxt, term or trunc
    env.close()
    episode = pool.start_episode(
        source,
        world,
        seed,
        player_id=player_id,
        sim_version=SIM_VERSION,
        layout_version=LAYOUT_VERSION,
    )
    extra = dict(poses=np.asarray(poses), reward_terms=np.asarray(terms)) if trace else {}
    pool.append_steps(episode, *(np.asarray(c) for c in zip(*steps, strict=True)), **extra)
    if end:
        pool.end_episode(episode, info["outcome"])
    return len(steps)


def finished_ddpg_run(data_dir, world: str, steps: int = 80) -> int:
    """A real ddpg run of ``steps`` steps in a SQLite pool under ``data_dir`` (checkpoints
    every 40, no evaluation): what the scripts that read a finished run are tested on."""
    from app.storage.pool import Pool
    from tests.learner.test_trainer import make_trainer

    pool = Pool.from_url(f"sqlite:///{data_dir / 'navcoach.db'}")
    pool.upgrade()
    run_id = pool.create_run(world, "ddpg", {})
    config = tiny_config("ddpg", checkpoint_every=40, eval_every=0, final_eval_missions=0)
    make_trainer(pool, run_id, "ddpg", config, steps, 0, data_dir / "ckpt").run()
    pool.close()
    return run_id


def finished_run_with_selection(data_dir: Path, **overrides) -> int:
    """A real ddpg run with 3 evaluated checkpoints, a 2-candidate selection round of 2 missions
    and a final evaluation of 2, as the trainer ends every run (``overrides``: more settings)."""
    from app.storage.pool import Pool
    from tests.learner.test_trainer import make_trainer

    pool = Pool.from_url(f"sqlite:///{data_dir / 'navcoach.db'}")
    pool.upgrade()
    run_id = pool.create_run("cluttered", "ddpg", {"method": "ddpg", "seed": 0})
    config = tiny_config(
        "ddpg",
        checkpoint_every=40,
        eval_every=40,
        selection_candidates=2,
        selection_missions=2,
        **overrides,
    )
    status = make_trainer(pool, run_id, "ddpg", config, 120, 0, data_dir / "ckpt").run()
    pool.heartbeat(run_id, status)  # as the learner process ends a run
    assert status == "finished"
    pool.close()
    return run_id
