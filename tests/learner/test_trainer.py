"""The training loop on the real world and a real pool (SQLite), with tiny networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from app.game.env import NavEnv
from app.learner.checkpoint import latest_checkpoint, load_state
from app.learner.policy import load_policy
from app.learner.trainer import Trainer, episode_seed
from tests.learner.helpers import SHORT_ENV, store_scripted_episode, tiny_config

METRICS = {
    "reward_mean",
    "q_mean",
    "critic_loss",
    "actor_loss",
    "demo_fraction",
    "env_steps_per_s",
    "updates_per_s",
    "episode_return",
    "eval_arrivals",
    "eval_collisions",
    "eval_timeouts",
}


@pytest.fixture
def sqlite_pool(tmp_path):
    from app.storage.pool import Pool

    pool = Pool.from_url(f"sqlite:///{tmp_path / 'pool.db'}")
    pool.upgrade()
    yield pool
    pool.close()


def make_trainer(pool, run_id, preset, config, steps, seed, root, **options) -> Trainer:
    """A trainer in the cluttered world with short episodes and no progress output."""
    return Trainer(
        pool,
        run_id,
        "cluttered",
        preset,
        config,
        steps,
        seed=seed,
        checkpoint_root=root,
        env_config=SHORT_ENV,
        progress=False,
        **options,
    )


def own_transitions(pool, run_id):
    return sum(len(b) for b in pool.read_transitions(0, sources=["agent"], run_id=run_id))


@pytest.mark.slow
def test_ddpgfd_run_learns_from_demos_and_records_everything(sqlite_pool, tmp_path):
    pool = sqlite_pool
    demos = store_scripted_episode(pool, seed=1) + store_scripted_episode(pool, seed=2)
    config = tiny_config()
    run_id = pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpgfd", config, 240, 3, tmp_path / "ckpt")
    assert trainer.run() == "finished"
    assert trainer.buffer.n_demo == demos
    assert own_transitions(pool, run_id) == 240 == trainer.env_steps
    episodes = [e for e in pool.recent_episodes(100) if e["run_id"] == run_id]
    assert sum(e["steps"] for e in episodes) == 240
    assert all(e["source"] == "agent" and e["outcome"] for e in episodes)
    series = pool.metrics(run_id)
    assert set(series) >= METRICS
    assert 0 < np.mean([v for _, v in series["demo_fraction"]]) <= 1
    ckpts = pool.checkpoints(run_id)
    assert [c["step"] for c in ckpts] == [60, 120, 180, 240]
    assert ckpts[1]["eval_results"]["missions"] == 1 and ckpts[0]["eval_results"] is None
    policy = load_policy(ckpts[-1]["path"])
    assert policy.card["steps"] == 240 and policy.card["preset"] == "ddpgfd"
    assert policy.card["weights"] == "the actor's weights at this step"
    state = load_state(latest_checkpoint(tmp_path / "ckpt", run_id))
    assert state["config"] == config.to_dict() and state["env_steps"] == 240


def test_demonstrations_recorded_during_a_run_join_the_buffer(pool, tmp_path):
    first = store_scripted_episode(pool, seed=1)
    run_id = pool.create_run("cluttered", "ddpgfd", {})
    trainer = make_trainer(pool, run_id, "ddpgfd", tiny_config(), 10, 0, tmp_path)
    trainer.resume()
    assert trainer.buffer.n_demo == first
    second = store_scripted_episode(pool, seed=2)
    store_scripted_episode(pool, world="corridor", seed=3)  # other world: not ours
    trainer._tail_demos()
    assert trainer.buffer.n_demo == first + second


def test_crowd_steps_are_demonstrations_only_when_a_run_asks_for_them(pool, tmp_path):
    scripted = store_scripted_episode(pool, seed=1)
    crowd = store_scripted_episode(pool, seed=2, source="crowd")
    run_id = pool.create_run("cluttered", "ddpgfd", {})
    default = make_trainer(pool, run_id, "ddpgfd", tiny_config(), 10, 0, tmp_path)
    default.resume()
    assert default.buffer.n_demo == scripted  # a load test's crowd never trains by default
    asked = make_trainer(
        pool, run_id, "ddpgfd", tiny_config(), 10, 0, tmp_path, demo_sources=("crowd",)
    )
    asked.resume()
    assert asked.buffer.n_demo == crowd


def test_ddpg_preset_ignores_demonstrations(pool, tmp_path):
    store_scripted_episode(pool, seed=1)
    run_id = pool.create_run("cluttered", "ddpg", {})
    trainer = make_trainer(pool, run_id, "ddpg", tiny_config("ddpg"), 10, 0, tmp_path)
    trainer.resume()
    assert trainer.buffer.n_demo == 0 and trainer.buffer.alpha == 0.0


def test_resume_rebuilds_own_steps_only_and_refuses_a_changed_configuration(pool, tmp_path):
    run_id = pool.create_run("cluttered", "ddpg", {})
    config = tiny_config("ddpg", checkpoint_every=20, eval_every=0)
    make_trainer(pool, run_id, "ddpg", config, 20, 0, tmp_path).run()
    other = pool.create_run("cluttered", "ddpg", {})  # another run's steps must not leak in
    make_trainer(pool, other, "ddpg", config, 20, 1, tmp_path).run()
    same = make_trainer(pool, run_id, "ddpg", config, 40, 0, tmp_path)
    assert "resumed from step-00000020; 20 own steps" in same.resume()
    assert len(same.buffer) == 20
    again = make_trainer(pool, run_id, "ddpg", config.replace(hidden=64), 40, 0, tmp_path)
    with pytest.raises(ValueError, match="hidden"):
        again.resume()


def test_pretraining_runs_once_on_the_demonstrations_before_self_play(pool, tmp_path):
    store_scripted_episode(pool, seed=1)
    store_scripted_episode(pool, seed=2)
    config = tiny_config(demo_pretrain_updates=7, eval_every=0, checkpoint_every=20)
    run_id = pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpgfd", config, 20, 0, tmp_path)
    assert trainer.run() == "finished"
    assert [c["step"] for c in pool.checkpoints(run_id)] == [0, 20]
    at_zero = load_state(latest_checkpoint(tmp_path, run_id).with_name("step-00000000"))
    assert at_zero["agent"]["updates"] == 7  # all before the first self-play step
    # resumed with more steps: the pre-training is in the checkpoint, not done again
    again = make_trainer(pool, run_id, "ddpgfd", config, 40, 0, tmp_path)
    updates_before = load_state(latest_checkpoint(tmp_path, run_id))["agent"]["updates"]
    assert again.run() == "finished"
    assert again.agent.updates - updates_before == pytest.approx(20 * 0.5, abs=1)


def _before_cloning(pool, tmp_path, **overrides):
    """A resumed ``td3fd-crowd`` trainer with 100 cloning steps to do on two scripted
    demonstrations, the networks its run starts from, and a batch to measure the cloning on."""
    from app.learner.ddpg import DDPGAgent

    store_scripted_episode(pool, seed=1)
    store_scripted_episode(pool, seed=2)
    config = tiny_config(
        "td3fd-crowd", demo_pretrain_updates=100, actor_lr=1e-3, checkpoint_every=20, **overrides
    )
    run_id = pool.create_run("cluttered", "td3fd-crowd", config.to_dict())
    trainer = make_trainer(pool, run_id, "td3fd-crowd", config, 20, 0, tmp_path)
    trainer.resume()
    return trainer, DDPGAgent(config, seed=0), trainer.buffer.sample(256, config.per_beta0)


def test_clone_pretraining_moves_the_actor_towards_the_demonstrations_and_nothing_else(
    pool, tmp_path
):
    from app.learner.updates import clone_loss

    trainer, fresh, batch = _before_cloning(
        pool,
        tmp_path,
        demo_pretrain_mode="clone",
        actor_average_tau=0.01,
        clone_anchor_weight=0.3,
        eval_every=0,
    )
    run_id = trainer.run_id
    with torch.no_grad():
        before = float(clone_loss(trainer.agent.actor, batch))
    assert trainer._pretrain_on_demos()
    state = load_state(latest_checkpoint(tmp_path, run_id))["agent"]
    assert state["updates"] == 0  # no TD step: the delayed actor steps start in phase
    with torch.no_grad():
        assert float(clone_loss(trainer.agent.actor, batch)) < 0.5 * before
    untouched = [c.state_dict() for c in fresh.critics]
    for trained, start in zip(state["critics"], untouched, strict=True):
        assert all(torch.equal(trained[k], v) for k, v in start.items())
    for copy_ in ("actor_target", "actor_average", "actor_anchor"):  # they start at the clone
        assert all(torch.equal(state[copy_][k], v) for k, v in state["actor"].items())


def test_the_guide_is_cloned_apart_frozen_and_drives_until_the_actor_scores_as_well(pool, tmp_path):
    from app.learner.trainer import _Window
    from app.learner.updates import clone_loss

    trainer, fresh, batch = _before_cloning(
        pool, tmp_path, demo_pretrain_mode="guide", eval_every=20, eval_missions=2
    )
    run_id, config = trainer.run_id, trainer.config
    with torch.no_grad():
        before = float(clone_loss(trainer.agent.guide, batch))
    assert trainer._pretrain_on_demos()
    with torch.no_grad():
        assert float(clone_loss(trainer.agent.guide, batch)) < 0.7 * before
    assert not trainer.agent.guide.input.previous_action  # blind, as the clones were
    assert not any(p.requires_grad for p in trainer.agent.guide.parameters())
    state = load_state(latest_checkpoint(tmp_path, run_id))  # the step-0 checkpoint
    for name, net in (("actor", fresh.actor), ("actor_target", fresh.actor_target)):
        assert all(torch.equal(state["agent"][name][k], v) for k, v in net.state_dict().items())
    assert trainer.guide_drives and state["guide_drives"]
    assert state["guide_eval"]["missions"] == 2 == trainer.guide_eval["missions"]
    series = pool.metrics(run_id)
    assert series["guide_drives"] == [(0, 1.0)] and "guide_arrivals" in series

    driven = []
    guide_act = trainer.agent.act_guide
    trainer.agent.act_guide = lambda obs: driven.append(1) or guide_act(obs)
    trainer.env = NavEnv("cluttered", SHORT_ENV)
    try:
        trainer._env_step()
        assert driven == [1]  # the guide chose the step's action
        assert len(trainer.rewards) == 1 and not trainer.actor_rewards
        trainer._report(_Window(started=0.0), now=1.0)
        assert "actor_reward_mean" not in pool.metrics(run_id)  # no own mission yet
        trainer.episode, trainer.guide_drives = None, False
        trainer._env_step()  # the actor's own mission
        assert driven == [1] and len(trainer.rewards) == 2
        assert [r for _, r in trainer.actor_rewards] == [trainer.rewards[-1]]
        trainer._report(_Window(started=0.0), now=1.0)
        [(_, own)] = pool.metrics(run_id)["actor_reward_mean"]
        assert own == pytest.approx(trainer.rewards[-1])
        # the own window spans the training window's steps, not its count of rows
        trainer.env_steps += config.reward_window
        trainer._env_step()
        assert [r for _, r in trainer.actor_rewards] == [trainer.rewards[-1]]
    finally:
        trainer.env.close()
    trainer.guide_drives = True

    better = {**trainer.guide_eval, "arrivals": 2, "collisions": 0, "mean_return": 1e9}
    trainer._choose_driver(better)
    assert not trainer.guide_drives
    worse = {**trainer.guide_eval, "arrivals": 0, "collisions": 2, "mean_return": -1e9}
    trainer._choose_driver(worse)
    assert trainer.guide_drives  # decided again at each evaluation

    again = make_trainer(pool, run_id, "td3fd-crowd", config, 40, 0, tmp_path)
    again.resume()
    assert again.pretrained and again.guide_drives and again.guide_eval == trainer.guide_eval
    for k, v in trainer.agent.guide.state_dict().items():
        assert torch.equal(again.agent.guide.state_dict()[k], v)


def test_the_guide_takes_its_share_of_missions_while_it_drives(pool, tmp_path):
    from app.learner.config import LearnerConfigError

    config = tiny_config(
        "td3fd-crowd", demo_pretrain_updates=10, demo_pretrain_mode="guide", guide_share=0.5
    )
    run_id = pool.create_run("cluttered", "td3fd-crowd", config.to_dict())
    trainer = make_trainer(pool, run_id, "td3fd-crowd", config, 20, 0, tmp_path)

    def draws() -> list[bool]:
        taken = []
        for episode in range(200):
            trainer.episodes = episode
            taken.append(trainer._guide_takes_mission())
        return taken

    assert not any(draws())  # the guide does not drive yet
    trainer.guide_drives = True
    first = draws()
    assert 70 < sum(first) < 130 and draws() == first  # about half, the same on a rerun
    whole = make_trainer(
        pool, run_id, "td3fd-crowd", config.replace(guide_share=1.0), 20, 0, tmp_path
    )
    whole.guide_drives = True
    assert whole._guide_takes_mission()
    with pytest.raises(LearnerConfigError, match="guide_share"):
        tiny_config(guide_share=0.5)  # no guide
    with pytest.raises(LearnerConfigError, match="guide_share"):
        config.replace(guide_share=0.0)


def test_a_guide_needs_pretraining_before_self_play_and_periodic_evaluations():
    from app.learner.config import LearnerConfigError

    for overrides in (
        dict(demo_pretrain_updates=0),
        dict(eval_every=0),
        dict(eval_missions=0),
        dict(warmup_self_play_steps=10, demo_pretrain_after_warmup=True),
    ):
        with pytest.raises(LearnerConfigError, match="demo_pretrain_mode='guide'"):
            tiny_config(
                "td3fd-crowd",
                demo_pretrain_mode="guide",
                **{"demo_pretrain_updates": 10, **overrides},
            )


def test_clone_after_the_warmup_runs_once_before_the_first_gradient_step(pool, tmp_path):
    from app.learner.trainer import _Window
    from app.learner.updates import clone_loss

    store_scripted_episode(pool, seed=1)
    store_scripted_episode(pool, seed=2)
    config = tiny_config(
        "td3fd-crowd",
        warmup_self_play_steps=30,
        demo_pretrain_updates=60,
        demo_pretrain_mode="clone",
        demo_pretrain_after_warmup=True,
        actor_lr=1e-3,
        eval_every=0,
        checkpoint_every=40,
    )
    run_id = pool.create_run("cluttered", "td3fd-crowd", config.to_dict())
    trainer = make_trainer(pool, run_id, "td3fd-crowd", config, 40, 0, tmp_path)
    trainer.resume()
    assert not trainer._pretraining_due()  # not before self-play
    untrained = {k: v.clone() for k, v in trainer.agent.actor.state_dict().items()}
    trainer.env = NavEnv("cluttered", SHORT_ENV)
    window = _Window(0.0)
    try:
        while trainer.env_steps < 29:  # the warm-up drives the untrained actor
            trainer._env_step()
            trainer._maybe_update(window)
        actor = trainer.agent.actor.state_dict()
        assert not trainer.pretrained and all(
            torch.equal(actor[k], v) for k, v in untrained.items()
        )
        trainer._env_step()
        trainer._maybe_update(window)  # step 30: the clone, no TD step yet
        assert trainer.pretrained and trainer.agent.updates == 0
        while trainer.env_steps < 34:
            trainer._env_step()
            trainer._maybe_update(window)
        assert trainer.agent.updates == 2
    finally:
        trainer.env.close()
    assert pool.checkpoints(run_id) == []  # kept by the next checkpoint, not one of its own
    batch = trainer.buffer.sample(256, config.per_beta0)  # own steps and demonstrations
    fresh = make_trainer(pool, run_id, "td3fd-crowd", config, 40, 0, tmp_path).agent
    with torch.no_grad():  # cloned, then two TD3 steps
        assert float(clone_loss(trainer.agent.actor, batch)) < 0.6 * float(
            clone_loss(fresh.actor, batch)
        )
    trainer.checkpoint(run_eval=False)
    again = make_trainer(pool, run_id, "td3fd-crowd", config, 80, 0, tmp_path)
    again.resume()
    assert again.pretrained and not again._pretraining_due()  # once per run


def test_clone_after_the_warmup_needs_a_warmup_and_pretraining():
    from app.learner.config import LearnerConfigError

    with pytest.raises(LearnerConfigError, match="demo_pretrain_after_warmup"):
        tiny_config(demo_pretrain_updates=10, demo_pretrain_after_warmup=True)
    with pytest.raises(LearnerConfigError, match="demo_pretrain_after_warmup"):
        tiny_config("td3fd-crowd", demo_pretrain_after_warmup=True)


def test_an_unknown_pretraining_mode_is_a_config_error():
    from app.learner.config import LearnerConfigError

    with pytest.raises(LearnerConfigError, match="demo_pretrain_mode"):
        tiny_config(demo_pretrain_mode="bc")


def test_pretraining_needs_a_batch_of_demonstrations(pool, tmp_path):
    config = tiny_config(demo_pretrain_updates=5, eval_every=0, checkpoint_every=10)
    run_id = pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpgfd", config, 10, 0, tmp_path)
    assert trainer.run() == "finished"  # no demos: says so and trains as usual
    assert [c["step"] for c in pool.checkpoints(run_id)] == [10]


def test_training_seconds_add_up_over_restarts(pool, tmp_path):
    config = tiny_config("ddpg", eval_every=20, checkpoint_every=20, eval_missions=1)
    run_id = pool.create_run("cluttered", "ddpg", config.to_dict())
    make_trainer(pool, run_id, "ddpg", config, 20, 0, tmp_path).run()
    first = pool.checkpoints(run_id)[-1]["eval_results"]["trained_s"]
    make_trainer(pool, run_id, "ddpg", config, 40, 0, tmp_path).run()
    second = pool.checkpoints(run_id)[-1]["eval_results"]["trained_s"]
    state = load_state(latest_checkpoint(tmp_path, run_id))
    assert 0 < first < second <= state["trained_s"]


def test_finished_run_chooses_on_a_selection_round_then_evaluates_the_choice(sqlite_pool, tmp_path):
    """The best checkpoints by the periodic evaluation drive a noisy selection round on seeds
    of their own; the best of them is served and gets the final evaluation (with and without
    laser noise, on other seeds, with intervals)."""
    from app.learner.evaluate import FINAL_EVAL_SEED, SELECTION_SEED
    from app.storage.checkpoint_ranking import score

    pool = sqlite_pool
    store_scripted_episode(pool, seed=1)
    config = tiny_config(
        "td3fd", eval_every=40, checkpoint_every=40, eval_missions=2, selection_candidates=2
    )
    run_id = pool.create_run("cluttered", "td3fd", config.to_dict())
    assert make_trainer(pool, run_id, "td3fd", config, 120, 0, tmp_path).run() == "finished"
    checkpoints = pool.checkpoints(run_id)
    picked = [c for c in checkpoints if c["final_eval"]]
    assert len(picked) == 2  # the two candidates, and only they, had a selection round
    others = [c for c in checkpoints if not c["final_eval"]]
    assert all(score(p["eval_results"]) >= score(o["eval_results"]) for p in picked for o in others)
    assert all(p["final_eval"]["selection"]["seed"] == SELECTION_SEED for p in picked)
    (chosen,) = [c for c in checkpoints if c["best"]]
    assert all(
        score(chosen["final_eval"]["selection"]) >= score(p["final_eval"]["selection"])
        for p in picked
    )
    final = chosen["final_eval"]
    assert final["missions"] == 2 and final["seed"] == FINAL_EVAL_SEED
    for key in ("noise_on", "noise_off"):
        low, high = final[key]["arrival_rate_95"]
        assert 0 <= low <= final[key]["arrivals"] / 2 <= high <= 1
    assert [bool(c["final_eval"] and c["final_eval"].get("noise_on")) for c in checkpoints].count(
        True
    ) == 1
    assert pool.best_checkpoint(run_id=run_id)["id"] == chosen["id"]
    assert "final_arrivals" in pool.metrics(run_id)
    # a restart of the finished run does not evaluate again
    again = make_trainer(pool, run_id, "td3fd", config, 120, 0, tmp_path)
    assert again.run() == "finished" and again.final_evaluation() is None


@pytest.mark.parametrize("stage", ["selection round", "final evaluation"])
def test_a_stop_during_the_end_of_run_evaluations_leaves_them_to_the_resume(
    sqlite_pool, tmp_path, monkeypatch, stage
):
    pool = sqlite_pool
    config = tiny_config("ddpg", eval_every=40, checkpoint_every=40, eval_missions=1)
    run_id = pool.create_run("cluttered", "ddpg", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpg", config, 80, 0, tmp_path)
    heartbeat = pool.heartbeat

    def stop_once_evaluating(*args, message=None, **kwargs):
        if message and message.startswith(stage):
            trainer.stop_requested = True  # as SIGTERM does
        heartbeat(*args, message=message, **kwargs)

    monkeypatch.setattr(pool, "heartbeat", stop_once_evaluating)
    assert trainer.run() == "stopped"

    def finals():
        return [
            (c["final_eval"] or {}).get("noise_on") is not None for c in pool.checkpoints(run_id)
        ]

    assert not any(finals())
    monkeypatch.setattr(pool, "heartbeat", heartbeat)
    assert make_trainer(pool, run_id, "ddpg", config, 80, 0, tmp_path).run() == "finished"
    assert finals().count(True) == 1
    # both checkpoints (the run's two candidates) finished their selection round
    assert all((c["final_eval"] or {}).get("selection") for c in pool.checkpoints(run_id))


def test_warmup_waits_for_own_steps_however_many_demonstrations(sqlite_pool, tmp_path):
    from app.game.env import NavEnv
    from app.learner.trainer import _Window

    pool = sqlite_pool
    for seed in range(3):
        store_scripted_episode(pool, seed=seed)
    config = tiny_config(
        warmup_self_play_steps=30, updates_per_step=1.0, eval_every=0, checkpoint_every=100
    )
    run_id = pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpgfd", config, 50, 0, tmp_path)
    trainer.resume()
    assert trainer.buffer.n_demo >= config.learning_starts  # demonstrations alone would start it
    trainer.env = NavEnv("cluttered", SHORT_ENV)
    window, first_update = _Window(0.0), None
    try:
        while trainer.env_steps < 50:
            trainer._env_step()
            trainer._maybe_update(window)
            if window.updates and first_update is None:
                first_update = trainer.env_steps
    finally:
        trainer.env.close()
    assert first_update == 30


def self_play_with_demos(pool, tmp_path, config, steps: int, demo_episodes: int):
    """A ddpgfd trainer after ``steps`` own steps (updating as a run does) beside
    ``demo_episodes`` stored scripted episodes; returns it and its metrics window."""
    from app.game.env import NavEnv
    from app.learner.trainer import _Window

    for seed in range(demo_episodes):
        store_scripted_episode(pool, seed=seed)
    run_id = pool.create_run("cluttered", "ddpgfd", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpgfd", config, steps, 0, tmp_path)
    trainer.resume()
    trainer.env = NavEnv("cluttered", SHORT_ENV)
    window = _Window(0.0)
    try:
        while trainer.env_steps < steps:
            trainer._env_step()
            trainer._maybe_update(window)
    finally:
        trainer.env.close()
    return trainer, window


def test_a_capped_run_learns_from_a_capped_share_of_demonstrations(sqlite_pool, tmp_path):
    """``demo_share_max`` reaches the run's batches: with several times more demonstrations
    than own steps, the sampled share (the ``demo_fraction`` metric) stays near the cap."""
    config = tiny_config(demo_share_max=0.2, updates_per_step=1.0, eval_every=0)
    trainer, window = self_play_with_demos(sqlite_pool, tmp_path, config, 40, 3)
    assert trainer.buffer.n_demo == 3 * trainer.buffer.n_agent
    assert window.updates > 10
    assert window.means()["demo_fraction"] == pytest.approx(0.2, abs=0.05)


@pytest.mark.parametrize("demos_only", [False, True])
def test_an_n_step_run_sums_each_episodes_own_rewards(sqlite_pool, tmp_path, demos_only):
    """``n_step`` reaches the run's batches through the pool: a demonstration row's reward is
    its episode's next n stored rewards, discounted, and the agent's own rows link too, unless
    ``n_step_demos_only`` keeps them one-step."""
    config = tiny_config(n_step=3, gamma=0.5, eval_every=0, n_step_demos_only=demos_only)
    trainer, _ = self_play_with_demos(sqlite_pool, tmp_path, config, 30, 2)
    stored = {}
    for chunk in sqlite_pool.read_transitions(0, sources=["scripted"], world="cluttered"):
        for episode, reward in zip(chunk.episode_ids.tolist(), chunk.rewards.tolist(), strict=True):
            stored.setdefault(episode, []).append(reward)
    (_, rewards), *_ = sorted(stored.items())
    batch = trainer.buffer.sample(2000, 0.0)
    row = int(np.flatnonzero(batch.indices == 0)[0])  # the first demonstration step
    assert batch.horizon[row].item() == 3.0
    assert batch.rewards[row].item() == pytest.approx(
        rewards[0] + 0.5 * rewards[1] + 0.25 * rewards[2]
    )
    own = ~batch.is_demo.numpy()
    assert own.any() and batch.horizon.numpy()[own].max() == (1.0 if demos_only else 3.0)


@pytest.mark.parametrize("share", [0.0, 0.5, 1.0])
def test_near_starts_make_up_the_share_of_self_play_episodes_asked_for(
    sqlite_pool, tmp_path, share
):
    """Each stored episode's seed replays its start: with share 1 every one starts within
    near_start_range of what the laser sees; with 0 each is the episode's own seed."""
    config = tiny_config("ddpg", near_start_share=share, eval_every=0, learning_starts=400)
    pool = sqlite_pool
    run_id = pool.create_run("cluttered", "ddpg", config.to_dict())
    trainer = make_trainer(pool, run_id, "ddpg", config, 400, 5, tmp_path)
    assert trainer.run() == "finished"
    episodes = sorted(
        (e for e in pool.recent_episodes(100) if e["run_id"] == run_id), key=lambda e: e["id"]
    )
    assert len(episodes) >= 10
    env = NavEnv("cluttered", SHORT_ENV)
    starts = [env.reset(seed=e["seed"])[1]["min_range"] for e in episodes]
    env.close()
    own = [e["seed"] == episode_seed(5, i) for i, e in enumerate(episodes)]
    near = [r < config.near_start_range for r in starts]
    if share == 0.0:
        assert all(own)
    elif share == 1.0:
        assert all(near) and not any(own)
    else:
        assert any(own) and not all(own)
        assert all(n for n, o in zip(near, own, strict=True) if not o)


def test_with_actor_averaging_checkpoints_hold_and_evaluations_drive_the_average(
    sqlite_pool, tmp_path
):
    """The exported actor is the running average, not the actor that explored; the state keeps
    both, so a resumed run goes on averaging."""
    config = tiny_config("td3fd", actor_average_tau=0.05)
    run_id = sqlite_pool.create_run("cluttered", "td3fd", config.to_dict())
    trainer = make_trainer(sqlite_pool, run_id, "td3fd", config, 120, 3, tmp_path / "ckpt")
    evaluated, served = [], trainer.agent.act_served
    trainer.agent.act_served = lambda obs: evaluated.append(obs) or served(obs)
    assert trainer.run() == "finished"
    assert evaluated  # the periodic evaluation at step 120 drove the average
    obs = np.random.default_rng(0).random(28, dtype=np.float32)
    exported = load_policy(sqlite_pool.checkpoints(run_id)[-1]["path"])
    np.testing.assert_allclose(exported.act(obs), trainer.agent.act_served(obs), atol=1e-6)
    assert not np.allclose(exported.act(obs), trainer.agent.act(obs), atol=1e-4)
    assert exported.card["weights"].startswith("a running average of the actor's weights")
    state = load_state(latest_checkpoint(tmp_path / "ckpt", run_id))
    average = state["agent"]["actor_average"]
    assert any(not torch.equal(average[k], w) for k, w in state["agent"]["actor"].items())
