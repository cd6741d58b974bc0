"""Evaluation: seeded missions, outcome counts, smoothness; the eval command."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from app.cli import main
from app.game.config import EnvConfig
from app.learner.evaluate import evaluate
from app.learner.networks import Actor
from app.learner.policy import model_card, save_actor

SHORT = replace(EnvConfig(), max_steps=25)


def test_outcomes_add_up_and_missions_are_seeded():
    def straight(obs):
        return np.array([1.0, 0.0], np.float32)

    a = evaluate(straight, "cluttered", 2, seed=5, env_config=SHORT)
    b = evaluate(straight, "cluttered", 2, seed=5, env_config=SHORT)
    assert a == b
    assert a.arrivals + a.collisions + a.timeouts == 2
    assert a.smoothness == 0.0  # never turned
    recorded = []
    evaluate(
        lambda o: np.array([0.5, 1.0], np.float32),
        "cluttered",
        1,
        seed=5,
        env_config=SHORT,
        record=lambda s, steps, out: recorded.append((s, len(steps))),
    )
    assert recorded[0][0] == 5 and 0 < recorded[0][1] <= 25


def test_smoothness_is_mean_absolute_change_of_angular_velocity():
    flip = {"w": 1.0}

    def zigzag(obs):
        flip["w"] = -flip["w"]
        return np.array([0.0, flip["w"]], np.float32)

    r = evaluate(zigzag, "cluttered", 1, seed=1, env_config=replace(SHORT, max_steps=10))
    # w alternates -1, +1, ... rad/s (w_max 1.0): first change 1.0, then 2.0 each step
    assert r.smoothness == pytest.approx((1.0 + 2.0 * 9) / 10)
    with pytest.raises(ValueError, match="missions"):
        evaluate(zigzag, "cluttered", 0)


@pytest.mark.slow
def test_eval_command_prints_json(tmp_path, capsys):
    path = tmp_path / "actor.pt"
    torch.manual_seed(0)
    save_actor(
        path, Actor(16), model_card(hidden=16, world="cluttered", steps=0, run_id=None, preset=None)
    )
    url = f"sqlite:///{tmp_path / 'pool.db'}"
    from app.storage.pool import Pool

    pool = Pool.from_url(url)
    pool.upgrade()
    rc = main(
        ["eval", "--checkpoint", str(path), "--missions", "2", "--json", "--database-url", url]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["missions"] == 2
    assert result["arrivals"] + result["collisions"] + result["timeouts"] == 2
    assert pool.episode_counts("cluttered")["eval"] == 2
    pool.close()


def test_eval_command_episode_steps_sets_the_time_limit(tmp_path, capsys):
    path = tmp_path / "actor.pt"
    save_actor(
        path, Actor(16), model_card(hidden=16, world="cluttered", steps=0, run_id=None, preset=None)
    )
    rc = main(
        ["eval", "--checkpoint", str(path), "--missions", "2", "--episode-steps", "3", "--json"]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["timeouts"] + result["collisions"] == 2  # nothing arrives within 3 steps


@pytest.mark.parametrize("argv", [["--episode-steps", "0"], ["--missions", "0"]])
def test_eval_command_refuses_bad_counts(tmp_path, capsys, argv):
    path = tmp_path / "actor.pt"
    save_actor(
        path, Actor(16), model_card(hidden=16, world="cluttered", steps=0, run_id=None, preset=None)
    )
    assert main(["eval", "--checkpoint", str(path), *argv]) == 2
    assert "must be at least 1" in capsys.readouterr().err


def test_collided_missions_are_named():
    def straight(obs):
        return np.array([1.0, 0.0], np.float32)

    result = evaluate(straight, "cluttered", 8, seed=5, env_config=replace(SHORT, max_steps=300))
    assert result.collisions > 0  # full speed ahead hits something on some of these missions
    assert len(result.collided_missions) == result.collisions
    again = [evaluate(straight, "cluttered", 1, seed=5 + i, env_config=replace(SHORT, max_steps=300))
             for i in result.collided_missions[:2]]  # fmt: skip
    assert all(r.collisions == 1 for r in again)
    assert result.to_dict()["collided_missions"] == result.collided_missions
