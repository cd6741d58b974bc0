"""The training loop: self-play in its own world, the pool tailed for demonstrations,
gradient steps at ``updates_per_step``, heartbeats, metrics, checkpoints and evaluations.

Everything goes through the storage API: self-play steps are written to the pool as source
``agent`` (with this run's id), demonstrations are read from it by watermark while training
runs, so steps that players record during a run join the buffer within ``pool_poll_s``; at the
same tail, demonstrations an operator excluded (and, when switched on, those below the quality
threshold) are held out of sampling (``app.learner.demonstrations`` states the mechanism), and
every checkpoint writes back how often each demonstration episode was sampled.

Resume rule (no transition lost or counted twice): the pool is the record of experience. A
self-play step counts once it is in the pool (steps are written in blocks of ``flush_steps``
and at every episode end and checkpoint). A learner started again for the same run loads
all of this run's ``agent`` transitions and the demonstrations from the pool into its buffer,
continues its step counter from the number of its own transitions there, closes the episodes
its run left open as ``aborted`` (their stored steps stay valid transitions), and takes networks,
optimisers, noise and random states from its newest checkpoint. Steps made after the last
write and before the kill were never stored and are not counted; gradient steps made after
the last checkpoint are redone from the checkpoint's networks.

Why one module of about 540 lines: the loop's state (the open episode, the buffer, the
demonstration watermark, the step and update counters) is shared by every phase above, and
resume has to restore all of it at once; the parts that need no loop state already live
beside it (``run_end``, ``demonstrations``, ``evaluate``, ``updates``, ``checkpoint``).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from app.game import SIM_VERSION
from app.game.config import EnvConfig
from app.game.env import SEED_BOUND, NavEnv
from app.game.layout import LAYOUT_VERSION
from app.game.reward import COLLIDED
from app.game.worlds import load_world
from app.learner import checkpoint as ckpt
from app.learner.config import LearnerConfig, LearnerConfigError
from app.learner.ddpg import DDPGAgent
from app.learner.demonstrations import DemoSelection
from app.learner.evaluate import evaluate
from app.learner.hindsight import Relabelled, relabel, relabel_trace, trace_steps
from app.learner.noise import ExplorationNoise
from app.learner.policy import model_card
from app.learner.replay import ReplayBuffer
from app.learner.run_end import RunEnd
from app.storage.checkpoint_ranking import score
from app.storage.models import DEFAULT_DEMO_SOURCES

AGENT_SOURCE = "agent"
HINDSIGHT_IDS = -(2**40)
"""Replay episode ids of hindsight copies start below this (self-play's are -1, -2, ...)."""


def episode_seed(run_seed: int, episode_index: int) -> int:
    """The self-play episode's seed: reproducible from the run seed and the episode number."""
    return int(np.random.SeedSequence([run_seed, episode_index]).generate_state(1)[0] >> 1)


NEAR_START_DRAWS = 64
"""Missions tried for a near start before the episode keeps its own: 13% of the cluttered
world's final-evaluation starts lie within 0.9 m (``scripts/collision-starts``, session 24),
so 64 tries all miss about once in 7,000 episodes."""
NEAR_START_STREAM = 1
"""Third entry of the near-start seed stream's key, apart from :func:`episode_seed`'s."""
GUIDE_STREAM = 2
"""Third entry of the key of the draw that gives a mission to the guide (``guide_share``)."""


@dataclass
class _Episode:
    seed: int
    obs: np.ndarray
    pool_id: int | None = None  # created with its first stored block: never an empty one
    rows: list[tuple] = field(default_factory=list)  # steps not yet written to the pool
    total: float = 0.0
    guided: bool = False  # driven by the guide (``demo_pretrain_mode='guide'``)
    # with hindsight goals only: (x, y, yaw) before each step and after the last, and every
    # step's (obs, action, next_obs, reward less its goal terms, collided)
    poses: list[tuple] = field(default_factory=list)
    path: list[tuple] = field(default_factory=list)


@dataclass
class _Window:
    """Sums since the last metrics row. An update's metrics are 0-d tensors, NaN where the
    update had no value (no demonstration in its batch, no actor step); they are summed with
    a count of the defined ones, without a sync per update."""

    started: float
    steps: int = 0
    updates: int = 0
    sums: dict[str, torch.Tensor] = field(default_factory=dict)
    counts: dict[str, torch.Tensor] = field(default_factory=dict)
    returns: list[float] = field(default_factory=list)

    def add(self, metrics: dict[str, torch.Tensor]) -> None:
        self.updates += 1
        for name, value in metrics.items():
            defined = torch.isfinite(value)
            self.sums[name] = self.sums.get(name, 0) + torch.where(defined, value, 0.0)
            self.counts[name] = self.counts.get(name, 0) + defined

    def means(self) -> dict[str, float]:
        """Each metric's mean over the updates that defined it (absent when none did)."""
        out = {}
        for name, total in self.sums.items():
            count = int(self.counts[name])
            if count:
                out[name] = float(total) / count
        return out


class _Stopped(Exception):
    """A stop request arrived during the final evaluation."""


class Trainer:
    """
    :param pool: a :class:`app.storage.pool.Pool`.
    :param run_id: the run row this learner reports to (created by the caller).
    :param total_steps: self-play environment steps to reach (counted across resumes).
    :param demo_sources: pool sources used as demonstrations (when ``config.use_demos``),
        checked against ``DEMO_SOURCES`` by the caller (``navcoach learn``, the run request).
    """

    def __init__(
        self,
        pool,
        run_id: int,
        world: str,
        preset: str,
        config: LearnerConfig,
        total_steps: int,
        seed: int,
        checkpoint_root: Path,
        env_config: EnvConfig | None = None,
        demo_sources: tuple[str, ...] = DEFAULT_DEMO_SOURCES,
        progress: bool = True,
    ):
        if total_steps < 1:
            raise ValueError(f"steps must be >= 1, got {total_steps}")
        self.pool, self.run_id, self.world, self.preset = pool, run_id, world, preset
        self.config, self.total_steps, self.seed = config, total_steps, seed
        self.checkpoint_root = Path(checkpoint_root)
        self.env_config = env_config or EnvConfig()
        self.demo_sources = tuple(demo_sources) if config.use_demos else ()
        self.progress = progress
        if config.torch_threads:
            torch.set_num_threads(config.torch_threads)
        self.agent = DDPGAgent(config, seed=seed)
        self.buffer = ReplayBuffer(
            config.buffer_size,
            alpha=config.per_alpha,
            eps_demo=config.per_eps_demo,
            seed=seed,
            demo_share_max=config.demo_share_max,
            n_step=config.n_step,
            gamma=config.gamma,
            n_step_demos_only=config.n_step_demos_only,
        )
        self.demos = DemoSelection(pool, world, self.buffer, config)
        self.noise = ExplorationNoise(config, seed=seed)
        self.env: NavEnv | None = None
        self.env_steps = 0
        self.episodes = 0
        self.hindsight_episodes = 0
        self.unrelabelled_demos: set[int] = set()
        """Demonstration episodes in the buffer whose hindsight copies are still to come."""
        self.copy_slots = np.zeros(self.buffer.capacity, dtype=bool)
        """Buffer slots that hold a hindsight copy (for the ``hindsight_fraction`` metric)."""
        self.update_credit = 0.0
        self.demo_watermark = 0
        self.rewards: deque[float] = deque(maxlen=config.reward_window)
        self.actor_rewards: deque[tuple[int, float]] | None = (
            deque() if config.demo_pretrain_mode == "guide" else None
        )
        """With a guide: (step, reward) of the actor's own missions in the last
        ``reward_window`` environment steps (metric ``actor_reward_mean``), since
        ``reward_mean`` also holds the guide's drives and a ratio read on it can be met by a
        driver that is never served (session 39). It spans the same steps as ``rewards``, not
        the same count: ``reward_window`` own rows would reach back twice as far while the
        guide drives half the missions, and the curve would lag the training curve. A resume
        starts it empty: the pool's rows do not say who drove them."""
        self.episode: _Episode | None = None
        self.stop_requested = False
        self.last_checkpoint_step = -1
        self.pretrained = False
        """Whether the ``demo_pretrain_updates`` steps are done (kept in the checkpoints)."""
        self.guide_eval: dict | None = None
        """The guide's evaluation on the periodic missions (``demo_pretrain_mode='guide'``),
        which the actor's must match before it drives."""
        self.guide_drives = False
        self._started = time.monotonic()
        self._trained_before = 0.0  # seconds of earlier starts of this run, from its checkpoint

    # -- set-up and resume ------------------------------------------------------------------

    def resume(self) -> str:
        """Restore the buffer from the pool and the networks from the newest checkpoint."""
        episode_ids: set[int] = set()
        for batch in self.pool.read_transitions(0, sources=[AGENT_SOURCE], run_id=self.run_id):
            self._buffer_batch(batch, is_demo=False)
            self.rewards.extend(batch.rewards.tolist())
            self.env_steps += len(batch)
            episode_ids.update(batch.episode_ids.tolist())
            self.pool.heartbeat(
                self.run_id,
                "running",
                step=self.env_steps,
                pid=os.getpid(),
                message=f"rebuilding the buffer: {self.env_steps} own steps",
            )
        self.episodes = len(episode_ids)
        self.pool.abort_open_episodes(run_id=self.run_id)
        latest = ckpt.latest_checkpoint(self.checkpoint_root, self.run_id)
        if latest is None:
            how = "fresh networks" if self.env_steps else "fresh start"
        else:
            state = ckpt.load_state(latest)
            # a field the checkpoint predates ran at its default
            stored = {**LearnerConfig().to_dict(), **state["config"]}
            changed = sorted(k for k, v in self.config.to_dict().items() if stored.get(k) != v)
            if changed:
                raise LearnerConfigError(
                    f"run {self.run_id} was trained with other values of {', '.join(changed)}; "
                    f"resume it with the configuration stored in {latest}"
                )
            self.agent.load_state_dict(state["agent"])
            self.noise.load_state_dict(state["noise"])
            self.buffer.rng.bit_generator.state = state["buffer_rng"]
            self.buffer.max_priority = state["max_priority"]
            self.update_credit = state["update_credit"]
            torch.set_rng_state(state["torch_rng"])
            self.last_checkpoint_step = state["env_steps"]
            # before the flag existed, pre-training could only come before the first checkpoint
            self.pretrained = bool(state.get("pretrained", True))
            self.guide_eval = state.get("guide_eval")
            self.guide_drives = bool(state.get("guide_drives", False))
            self._trained_before = float(state.get("trained_s", 0.0))
            how = f"resumed from {latest.name}"
        if self.demo_sources:
            self.demos.start()
        self._tail_demos()
        return (
            f"{how}; {self.env_steps} own steps and {self.buffer.n_demo} demonstrations "
            f"in the buffer"
        )

    def _end_in_pool(self, episode_id: int, outcome: str) -> None:
        from app.storage.pool import PoolError

        # already closed (e.g. by the server's clean-up of open episodes) is fine
        with contextlib.suppress(PoolError):
            self.pool.end_episode(episode_id, outcome)

    def _tail_demos(self) -> None:
        """New demonstrations into the buffer, then the pool's exclusions and quality scores
        applied to every demonstration slot (``DemoSelection.refresh``)."""
        if not self.demo_sources:
            return
        for batch in self.pool.read_transitions(
            self.demo_watermark, sources=self.demo_sources, world=self.world
        ):
            first = self.buffer.n_demo
            self._buffer_batch(batch, is_demo=True)
            self.demos.added(first, batch.episode_ids)
            self.demo_watermark = int(batch.ids[-1])
            if self.config.hindsight_demos:
                self.unrelabelled_demos.update(np.unique(batch.episode_ids).tolist())
        if self.unrelabelled_demos:
            self._relabel_finished_demos()
        self.demos.refresh()

    def _relabel_finished_demos(self) -> None:
        """``hindsight_goals`` copies of each demonstration episode that has ended (one still
        being played waits for a later tail), mapped to their episode like its own steps."""
        for episode_id in sorted(self.unrelabelled_demos):
            episode = self.pool.get_episode(episode_id)
            if episode is not None and episode["outcome"] is None:
                continue
            self.unrelabelled_demos.discard(episode_id)
            trace = self.pool.episode_trace(episode_id)
            n = trace_steps(trace) if trace is not None else 0
            if not n:
                continue
            rng = np.random.default_rng([self.seed, episode_id])
            goal_steps = rng.integers(0, n, self.config.hindsight_goals)
            reward_cfg = self.env_config.reward
            for copy in relabel_trace(trace, reward_cfg, goal_steps, self._min_goal_distance()):
                first = self.buffer.n_demo
                self._add_copy(copy, is_demo=True)
                self.demos.added(first, np.full(len(copy.actions), episode_id))

    def _buffer_batch(self, batch, *, is_demo: bool) -> None:
        """Copy one chunk read from the pool into the replay buffer."""
        self._add_rows(
            batch.obs,
            batch.actions,
            batch.rewards,
            batch.next_obs,
            batch.terminated,
            np.full(len(batch), is_demo),
            episode_ids=batch.episode_ids,
        )

    def _add_rows(self, *rows: np.ndarray, episode_ids: np.ndarray, copy: bool = False) -> None:
        """``ReplayBuffer.add``, remembering which slots now hold hindsight copies."""
        self.copy_slots[self.buffer.add(*rows, episode_ids=episode_ids)] = copy

    # -- self-play -------------------------------------------------------------------------

    def _start_episode(self) -> None:
        seed, obs, info = self._reset()
        self.episodes += 1
        self.noise.reset()
        self.episode = _Episode(seed, obs, guided=self._guide_takes_mission())
        if self.config.hindsight_goals:
            self.episode.poses.append(info["pose"])

    def _guide_takes_mission(self) -> bool:
        """While the guide drives, it takes each mission with probability ``guide_share``."""
        share = self.config.guide_share
        if not self.guide_drives or share >= 1.0:
            return self.guide_drives
        return bool(
            np.random.default_rng([self.seed, self.episodes, GUIDE_STREAM]).random() < share
        )

    def _reset(self) -> tuple[int, np.ndarray, dict]:
        """Reset the env for the next episode: its own seed or, with probability
        ``near_start_share``, the first seed of a stream (of the run seed and the episode
        number) whose start is within ``near_start_range``; its own where none of
        ``NEAR_START_DRAWS`` is (a reset only places the robot; nothing is stepped)."""
        own = episode_seed(self.seed, self.episodes)
        share = self.config.near_start_share
        rng = np.random.default_rng([self.seed, self.episodes, NEAR_START_STREAM])
        if share and rng.random() < share:
            for candidate in rng.integers(SEED_BOUND, size=NEAR_START_DRAWS):
                obs, info = self.env.reset(seed=int(candidate))
                if info["min_range"] < self.config.near_start_range:
                    return int(candidate), obs, info
        return own, *self.env.reset(seed=own)

    def _flush(self) -> None:
        """Write the episode's pending steps to the pool (opening its pool episode first)."""
        ep = self.episode
        if ep is None or not ep.rows:
            return
        if ep.pool_id is None:
            ep.pool_id = self.pool.start_episode(
                AGENT_SOURCE,
                self.world,
                ep.seed,
                run_id=self.run_id,
                sim_version=SIM_VERSION,
                layout_version=LAYOUT_VERSION,
                meta={"preset": self.preset},
            )
        columns = (np.asarray(c) for c in zip(*ep.rows, strict=True))
        self.pool.append_steps(ep.pool_id, *columns)
        ep.rows.clear()

    def _env_step(self) -> float | None:
        """One self-play step; returns the episode's return when it ended."""
        if self.episode is None:
            self._start_episode()
        ep = self.episode
        act = self.agent.act_guide if ep.guided else self.agent.act
        action = self.noise.perturb(act(ep.obs), self.env_steps)
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        row = (ep.obs, action, np.float32(reward), next_obs, terminated, truncated)
        ep.rows.append(row)
        self._add_rows(
            ep.obs[None],
            action[None],
            np.array([reward], np.float32),
            next_obs[None],
            np.array([terminated]),
            np.zeros(1, dtype=bool),
            episode_ids=np.array([-self.episodes]),  # never a pool id: those are > 0
        )
        self.rewards.append(float(reward))
        if self.actor_rewards is not None and not ep.guided:
            self.actor_rewards.append((self.env_steps, float(reward)))
        if self.actor_rewards:
            while self.actor_rewards[0][0] <= self.env_steps - self.config.reward_window:
                self.actor_rewards.popleft()
        ep.total += reward
        if self.config.hindsight_goals:
            terms = info["reward_components"]
            goal_free = reward - terms["progress"] - terms["arrival"]
            ep.path.append((ep.obs, action, next_obs, goal_free, info["outcome"] == COLLIDED))
            ep.poses.append(info["pose"])
        ep.obs = next_obs
        self.env_steps += 1
        if terminated or truncated:
            self._add_hindsight(ep)
            self._flush()
            self.pool.end_episode(ep.pool_id, info["outcome"])
            self.episode = None
            return ep.total
        if len(ep.rows) >= self.config.flush_steps:
            self._flush()
        return None

    def _add_hindsight(self, ep: _Episode) -> None:
        """The ended episode's ``hindsight_goals`` relabelled copies into the buffer (never
        the pool, which holds what happened); each copy is an episode of its own for n-step
        sums. A resumed run relabels only the episodes it plays after resuming."""
        if not ep.path:
            return
        obs, actions, next_obs, goal_free, collided = (
            np.asarray(c) for c in zip(*ep.path, strict=True)
        )
        copies = relabel(
            np.asarray(ep.poses),
            obs,
            actions,
            next_obs,
            goal_free,
            collided,
            self.env_config.reward,
            np.random.default_rng(ep.seed).integers(0, len(actions), self.config.hindsight_goals),
            min_distance=self._min_goal_distance(),
        )
        for copy in copies:
            self._add_copy(copy, is_demo=False)

    def _add_copy(self, copy: Relabelled, *, is_demo: bool) -> None:
        """One hindsight copy into the buffer, an episode of its own for n-step sums."""
        self.hindsight_episodes += 1
        self._add_rows(
            copy.obs,
            copy.actions,
            copy.rewards,
            copy.next_obs,
            copy.terminated,
            np.full(len(copy.actions), is_demo),
            # below every self-play id (-1, -2, ...), never a pool id (> 0)
            episode_ids=np.full(len(copy.actions), HINDSIGHT_IDS - self.hindsight_episodes),
            copy=True,
        )

    def _min_goal_distance(self) -> float:
        """The world's shortest mission: a copy starts at least this far from its goal."""
        world = self.env.world if self.env is not None else load_world(self.world)
        return world.start_goal_distance[0]

    def _maybe_update(self, window: _Window) -> None:
        cfg = self.config
        if self.buffer.n_sampleable < max(cfg.learning_starts, cfg.batch_size):
            return
        if self.env_steps < cfg.warmup_self_play_steps:
            return
        if self._pretraining_due() and not self._pretrain_on_demos():
            return  # stopped: the loop ends, a resume pre-trains again
        self.update_credit += cfg.updates_per_step
        while self.update_credit >= 1.0:
            self.update_credit -= 1.0
            self._gradient_step(window)

    def _gradient_step(self, window: _Window) -> None:
        cfg = self.config
        beta = cfg.per_beta0 + (1.0 - cfg.per_beta0) * min(1.0, self.env_steps / cfg.per_beta_steps)
        batch = self.buffer.sample(cfg.batch_size, beta)
        stats = self.agent.update(batch)
        self.buffer.update_priorities(batch.indices, stats.priorities)
        self.demos.sampled(batch.indices, stats.td_error)
        metrics = stats.metrics
        if cfg.hindsight_goals:
            share = torch.tensor(float(self.copy_slots[batch.indices].mean()))
            metrics = {**metrics, "hindsight_fraction": share}
        window.add(metrics)

    def _pretraining_due(self) -> bool:
        """Before the first self-play step of a fresh run, or with
        ``demo_pretrain_after_warmup`` once the warm-up has ended; once per run."""
        cfg = self.config
        if not cfg.demo_pretrain_updates or self.pretrained:
            return False
        if cfg.demo_pretrain_after_warmup:
            return self.env_steps >= cfg.warmup_self_play_steps
        return self.env_steps == 0

    def _pretrain_on_demos(self) -> bool:
        """``demo_pretrain_updates`` steps (``demo_pretrain_mode``); before self-play a
        checkpoint at step 0 keeps them, after the warm-up the next checkpoint does.
        Returns False when a stop request cut it short."""
        n, cfg = self.config.demo_pretrain_updates, self.config
        if self.buffer.n_demo_sampleable < cfg.batch_size:
            self._say(
                f"no pre-training: {self.buffer.n_demo_sampleable} demonstrations < one batch"
            )
            self.pretrained = True  # once per run, even with too few demonstrations
            return True
        clone = cfg.demo_pretrain_mode in ("clone", "guide")
        window, next_report = _Window(time.monotonic()), time.monotonic() + cfg.heartbeat_s
        next_poll = time.monotonic() + cfg.pool_poll_s
        for done in range(1, n + 1):
            if self.stop_requested:
                return False
            if time.monotonic() >= next_poll:  # exclusions apply during pre-training too
                self._tail_demos()
                next_poll = time.monotonic() + cfg.pool_poll_s
            if self.buffer.n_demo_sampleable == 0:
                self._say("pre-training stopped: every demonstration is held out")
                break
            if clone:
                loss = self.agent.clone(self.buffer.sample(cfg.batch_size, cfg.per_beta0))
            else:
                self._gradient_step(window)
            if time.monotonic() >= next_report or done == n:
                next_report = time.monotonic() + cfg.heartbeat_s
                message = f"pre-training on {self.buffer.n_demo} demonstrations: {done}/{n} updates"
                message += f" (cloning loss {float(loss):.4f})" if clone else ""
                self.pool.heartbeat(self.run_id, "running", step=self.env_steps, message=message)
                self._say(message)
        if cfg.demo_pretrain_mode == "clone":
            self.agent.start_targets_at_actor()
        elif cfg.demo_pretrain_mode == "guide":
            self._evaluate_guide()
        self.pretrained = True
        if not self.env_steps:
            self.checkpoint(run_eval=False)
        return True

    def _evaluate_guide(self) -> None:
        """Freeze the cloned guide and score it on the periodic missions; it drives until the
        actor's evaluation scores as well (``demo_pretrain_mode='guide'``)."""
        self.agent.freeze_guide()
        n = self.config.eval_missions
        result = evaluate(
            self.agent.act_guide,
            self.world,
            n,
            env_config=self.env_config,
            record=self._alive("evaluating the guide", n),
        )
        self.guide_eval, self.guide_drives = result.to_dict(), True
        self.pool.add_metrics(
            self.run_id,
            self.env_steps,
            {
                "guide_arrivals": float(result.arrivals),
                "guide_collisions": float(result.collisions),
                "guide_drives": 1.0,
            },
        )
        self._say(
            f"the guide arrived in {result.arrivals}/{n} missions, collided in "
            f"{result.collisions}; it drives until the actor scores as well"
        )

    def _choose_driver(self, eval_results: dict) -> None:
        """After an evaluation of the actor: the better of it and the guide drives (ties to
        the actor), by the ranking rule's score."""
        if self.guide_eval is None:
            return
        self.guide_drives = score(eval_results) < score(self.guide_eval)
        self.pool.add_metrics(
            self.run_id, self.env_steps, {"guide_drives": float(self.guide_drives)}
        )

    def _say(self, message: str) -> None:
        if self.progress:
            print(f"run {self.run_id}: {message}", file=sys.stderr)

    def _elapsed(self) -> float:
        """Seconds this run's learner has run, summed over its starts (pauses excluded)."""
        return self._trained_before + time.monotonic() - self._started

    # -- reporting --------------------------------------------------------------------------

    def _report(self, window: _Window, now: float) -> None:
        elapsed = max(now - window.started, 1e-9)
        values = {
            "env_steps_per_s": window.steps / elapsed,
            "updates_per_s": window.updates / elapsed,
        }
        if self.rewards:
            values["reward_mean"] = float(np.mean(self.rewards))
        if self.actor_rewards:
            values["actor_reward_mean"] = float(np.mean([r for _, r in self.actor_rewards]))
        values.update(window.means())
        if window.returns:
            values["episode_return"] = float(np.mean(window.returns))
        values = {k: v for k, v in values.items() if np.isfinite(v)}
        self.pool.add_metrics(self.run_id, self.env_steps, values)
        message = (
            f"step {self.env_steps}/{self.total_steps}, "
            f"{values['env_steps_per_s']:.0f} steps/s, "
            f"{values['updates_per_s']:.1f} updates/s, buffer {len(self.buffer)} "
            f"({self.buffer.n_demo} demos, {self.buffer.n_held_out} held out)"
        )
        self.pool.heartbeat(
            self.run_id, "running", step=self.env_steps, message=message, pid=os.getpid()
        )
        if self.progress:
            print(
                message
                + (f", reward_mean {values['reward_mean']:.2f}" if "reward_mean" in values else ""),
                file=sys.stderr,
            )

    def _alive(self, what: str, total: int, stoppable: bool = False):
        """An evaluation's per-mission callback that keeps the heartbeat fresh (they take a
        while) and says how far it is; a ``stoppable`` one gives up on a stop request."""
        done = []

        def record(_seed: int, _steps: list, outcome: str) -> None:
            if stoppable and self.stop_requested:
                raise _Stopped
            done.append(outcome)
            self.pool.heartbeat(
                self.run_id,
                "running",
                step=self.env_steps,
                message=f"{what}: mission {len(done)}/{total}",
            )

        return record

    def final_evaluation(self) -> dict | None:
        """The end-of-run selection round and final evaluation (:mod:`app.learner.run_end`;
        a resumed finished run whose evaluations were cut short does what is missing)."""

        def recorder(what: str, missions: int):
            return self._alive(what, missions, stoppable=True)

        try:
            end = RunEnd(
                self.pool,
                self.run_id,
                self.world,
                self.config,
                self.env_config,
                recorder,
                self._say,
            )
            result = end.finish()
        except _Stopped:  # a restart of the finished run evaluates again
            return None
        if result is None:
            return None
        on, off, n = result["noise_on"], result["noise_off"], result["missions"]
        self.pool.add_metrics(
            self.run_id,
            self.env_steps,
            {"final_arrivals": float(on["arrivals"]), "final_collisions": float(on["collisions"])},
        )
        self._say(
            f"final evaluation (laser noise on): {on['arrivals']}/{n} arrived, "
            f"{on['collisions']} collided; noise off: {off['arrivals']}/{n}, {off['collisions']}"
        )
        return result

    def checkpoint(self, run_eval: bool) -> Path:
        """Save a checkpoint at the current step (after writing pending steps to the pool)."""
        self._flush()
        trained_s = self._elapsed()
        eval_results = None
        if run_eval and self.config.eval_missions > 0:
            result = evaluate(
                self.agent.act_served,
                self.world,
                self.config.eval_missions,
                env_config=self.env_config,
                record=self._alive("evaluating", self.config.eval_missions),
            )
            # what the learner had spent when this evaluation began (earlier ones included)
            eval_results = {**result.to_dict(), "trained_s": round(trained_s, 1)}
            self.pool.add_metrics(self.run_id, self.env_steps, result.metrics())
            self._choose_driver(eval_results)
        card = model_card(
            hidden=self.config.hidden,
            heading_input=self.config.heading_input,
            previous_action=self.config.actor_previous_action,
            world=self.world,
            steps=self.env_steps,
            run_id=self.run_id,
            preset=self.preset,
            eval_results=eval_results,
            robot=self.env_config.robot,
            actor_average_tau=self.config.actor_average_tau,
        )
        state = {
            "agent": self.agent.state_dict(),
            "noise": self.noise.state_dict(),
            "buffer_rng": self.buffer.rng.bit_generator.state,
            "max_priority": self.buffer.max_priority,
            "update_credit": self.update_credit,
            "torch_rng": torch.get_rng_state(),
            "env_steps": self.env_steps,
            "trained_s": self._elapsed(),
            "episodes": self.episodes,
            "demo_watermark": self.demo_watermark,
            "pretrained": self.pretrained,
            "guide_eval": self.guide_eval,
            "guide_drives": self.guide_drives,
            "config": self.config.to_dict(),
            "env_config": self.env_config.to_dict(),
            "world": self.world,
            "preset": self.preset,
            "seed": self.seed,
        }
        path = ckpt.save_checkpoint(
            self.checkpoint_root,
            self.run_id,
            self.env_steps,
            self.agent.served_actor,
            card,
            state,
        )
        self.pool.add_checkpoint(
            self.run_id,
            self.env_steps,
            str(path),
            eval_results,
            demo_usage=self.demos.take_usage(),
        )
        self.last_checkpoint_step = self.env_steps
        return path

    # -- the loop ---------------------------------------------------------------------------

    def run(self) -> str:
        """Train until ``total_steps``; returns the final status ("finished" or "stopped")."""
        cfg = self.config
        self._started = time.monotonic()
        message = self.resume()
        self.pool.heartbeat(
            self.run_id, "running", step=self.env_steps, message=message, pid=os.getpid()
        )
        self._say(message)
        if self._pretraining_due() and not self._pretrain_on_demos():
            return "stopped"  # nothing saved: a restart pre-trains from scratch
        self.env = NavEnv(self.world, self.env_config)
        now = time.monotonic()
        window, next_poll, next_report = _Window(now), now + cfg.pool_poll_s, now + cfg.heartbeat_s
        try:
            while self.env_steps < self.total_steps and not self.stop_requested:
                ended = self._env_step()
                window.steps += 1
                if ended is not None:
                    window.returns.append(ended)
                self._maybe_update(window)
                now = time.monotonic()
                if now >= next_poll:
                    self._tail_demos()
                    next_poll = now + cfg.pool_poll_s
                if now >= next_report:
                    self._report(window, now)
                    window, next_report = _Window(now), now + cfg.heartbeat_s
                if self.env_steps % cfg.checkpoint_every == 0:
                    self.checkpoint(run_eval=self._eval_due())
            if self.last_checkpoint_step != self.env_steps:
                finished = self.env_steps >= self.total_steps
                self.checkpoint(run_eval=finished and self.config.eval_every > 0)
            self._report(window, time.monotonic())
        finally:
            self.env.close()
        if self.episode is not None and self.episode.pool_id is not None:
            # stopped mid-episode: its stored steps stay valid transitions
            self._end_in_pool(self.episode.pool_id, "aborted")
        self.episode = None
        if self.env_steps >= self.total_steps and not self.stop_requested:
            self.final_evaluation()
        # a stop during the final evaluation leaves the run to be resumed, which evaluates
        done = self.env_steps >= self.total_steps and not self.stop_requested
        return "finished" if done else "stopped"

    def _eval_due(self) -> bool:
        """True when a multiple of ``eval_every`` was passed since the last checkpoint."""
        every = self.config.eval_every
        return every > 0 and self.env_steps // every > max(self.last_checkpoint_step, 0) // every
