"""Prioritized replay with a permanent demonstration region.

Slots ``[0, n_demo)`` hold demonstrations (human and scripted steps) in arrival order and are
never overwritten; the learner's own steps live in a ring over ``[n_demo, capacity)``. A
demonstration that arrives after the ring has grown into its slot takes that slot from the
agent step that held it (agent steps are the evictable kind), and the ring shrinks by one.
Sampling is proportional to ``p^alpha`` through a :class:`SumTree`; ``alpha = 0`` is uniform
replay, which is how the ``ddpg`` preset runs through the same code.

Importance weights ``w_i = (N P_i)^-beta`` are normalised by the batch maximum, so the
largest weight in a batch is 1 (and ``N`` cancels).

With ``demo_share_max`` below 1, a batch holds at most that share of demonstrations in
expectation: where their priority mass would give them more, each row first picks its region
(demonstrations with probability ``demo_share_max``) and then a slot proportionally within it.
The importance weights use those probabilities. Why: demonstrations are permanent and a live
pool's grow without bound, so without a cap the agent's own steps, the only ones with its own
mistakes in them, become a vanishing share of what it learns from.

With ``n_step`` above 1, a sampled transition's reward is the discounted sum of its episode's
next ``n`` rewards and its ``next_obs`` the state after them (``horizon`` says how many there
were: fewer where the episode ended or its next steps are not in the buffer). The buffer links
each slot to the next step of the same episode as steps arrive (``episode_ids``; a player's
steps interleave with other players' in the pool, so neighbouring slots are not the same
episode), and a link counts only while the slot it points to still holds that episode.
Why: a collision's -200 and the proximity penalties before it then reach the states n steps
earlier in one update, instead of through n bootstraps of a critic that has not learned them
yet (DDPGfD and D4PG use n-step returns; REFERENCE.md). With ``n_step_demos_only`` only
demonstration rows sum; the agent's own rows stay one-step (its exploring steps' sums are the
off-policy, high-variance ones).

The learner can hold demonstration slots out of sampling (moderation, a minimum quality) and
weight each one's ``eps_D`` bonus (``select_demos``): a held-out slot has priority 0, which the
sum tree never samples; its data stays, so taking it back costs nothing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from app.game.layout import ACT_DIM, OBS_DIM
from app.learner.sum_tree import SumTree


class ReplayError(ValueError):
    """Bad input to the replay buffer (shape, non-finite values, overfull demo region)."""


class Batch(NamedTuple):
    obs: torch.Tensor  # float32 [B, 28]
    actions: torch.Tensor  # float32 [B, 2]
    rewards: torch.Tensor  # float32 [B]
    next_obs: torch.Tensor  # float32 [B, 28]
    terminated: torch.Tensor  # float32 [B], 1.0 where the episode really ended
    horizon: torch.Tensor  # float32 [B], steps summed in ``rewards`` (1 without n-step)
    weights: torch.Tensor  # float32 [B], importance weights, max 1
    is_demo: torch.Tensor  # bool [B]
    indices: np.ndarray  # int64 [B], slots for update_priorities


class ReplayBuffer:
    """
    :param capacity: total slots, demonstrations included.
    :param alpha: priority exponent (0 = uniform).
    :param eps_demo: extra priority of demonstration slots (added on every update).
    :param seed: seed of the sampling generator.
    :param demo_share_max: the largest expected share of demonstrations in a batch (1: no cap).
    :param n_step: rewards summed per sampled transition (1: one-step returns).
    :param gamma: the discount of that sum (needed with ``n_step`` > 1).
    :param n_step_demos_only: sum only demonstration rows; the agent's own stay one-step.
    """

    def __init__(
        self,
        capacity: int,
        *,
        alpha: float,
        eps_demo: float = 0.0,
        seed: int = 0,
        demo_share_max: float = 1.0,
        n_step: int = 1,
        gamma: float | None = None,
        n_step_demos_only: bool = False,
        obs_dim: int = OBS_DIM,
        act_dim: int = ACT_DIM,
    ):
        if capacity < 1:
            raise ReplayError(f"replay capacity must be >= 1, got {capacity}")
        if alpha < 0:
            raise ReplayError(f"replay alpha must be >= 0, got {alpha}")
        self.capacity = int(capacity)
        if not 0.0 < demo_share_max <= 1.0:
            raise ReplayError(f"demo_share_max must be in (0, 1], got {demo_share_max}")
        if n_step < 1:
            raise ReplayError(f"n_step must be >= 1, got {n_step}")
        if n_step > 1 and (gamma is None or not 0.0 <= gamma <= 1.0):
            raise ReplayError(f"n_step {n_step} needs a discount gamma in [0, 1], got {gamma}")
        self.n_step = int(n_step)
        self.n_step_demos_only = bool(n_step_demos_only)
        self.gamma = gamma
        self.alpha = float(alpha)
        self.demo_share_max = float(demo_share_max)
        self.eps_demo = float(eps_demo)
        self.rng = np.random.default_rng(seed)
        # one packed float32 row per slot, so that a batch is a single gather
        self._cols = _columns(obs_dim, act_dim)
        self.data = np.zeros((capacity, self._cols["terminated"].stop), dtype=np.float32)
        self.tree = SumTree(capacity)
        self.max_priority = 1.0
        self.n_demo = 0
        self.n_agent = 0
        self._ptr = 0  # next agent slot, always in [n_demo, capacity)
        self._held_out = np.zeros(capacity, dtype=bool)  # demonstration slots never sampled
        self.n_held_out = 0
        self._bonus = np.ones(capacity)  # weight on eps_demo of each demonstration slot
        self._weighted = False  # some weight differs from 1
        # n-step links: the slot of the episode's next step (-1: none yet) and each slot's
        # episode, so that a link into a slot since overwritten or moved is not followed
        self._next = np.full(capacity, -1, dtype=np.int64)
        self._episode = np.full(capacity, _NO_EPISODE, dtype=np.int64)
        self._tail: dict[int, int] = {}  # episode -> slot of its newest step, while it runs

    def __len__(self) -> int:
        return self.n_demo + self.n_agent

    @property
    def n_sampleable(self) -> int:
        """Slots that sampling can return (the held-out demonstrations not counted)."""
        return len(self) - self.n_held_out

    @property
    def n_demo_sampleable(self) -> int:
        """Demonstration slots that sampling can return (the held-out ones not counted)."""
        return self.n_demo - self.n_held_out

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        is_demo: np.ndarray,
        episode_ids: np.ndarray | None = None,
    ) -> np.ndarray:
        """Copy N transitions in, each at the current maximum priority; returns the slot of
        each row. ``episode_ids`` (one int per row, rows of an episode in time order, within
        and across calls) links each step to its episode's next one for n-step returns (with
        ``n_step`` > 1 only)."""
        fields, is_demo = self._checked(obs, actions, rewards, next_obs, terminated, is_demo)
        if episode_ids is not None:
            episode_ids = np.asarray(episode_ids, dtype=np.int64)
            if episode_ids.shape != is_demo.shape:
                raise ReplayError(
                    f"replay add: episode_ids has shape {episode_ids.shape}, "
                    f"expected {is_demo.shape}"
                )
        demo_rows = np.flatnonzero(is_demo)
        agent_rows = np.flatnonzero(~is_demo)
        slots = np.empty(is_demo.size, dtype=np.int64)
        if demo_rows.size:
            slots[demo_rows] = self._demo_slots(demo_rows.size)
            self._write(slots[demo_rows], demo_rows, fields)
        if agent_rows.size:
            slots[agent_rows] = self._agent_slots(agent_rows.size)
            self._write(slots[agent_rows], agent_rows, fields)
        if episode_ids is not None and self.n_step > 1:  # links serve n-step sums only
            self._link(slots, episode_ids, fields["terminated"])
        return slots

    def sample(self, batch_size: int, beta: float) -> Batch:
        if len(self) == 0:
            raise ReplayError("cannot sample from an empty replay buffer")
        idx, p = self._capped_sample(batch_size)
        if idx is None:
            idx, p = self.tree.sample(batch_size, self.rng)
        weights = (p * (1.0 / p.min())) ** -beta if beta > 0 else np.ones(batch_size)
        rows = self.data.take(idx, axis=0)
        horizon = np.ones(batch_size, dtype=np.float32)
        if self.n_step > 1:
            self._n_step_rows(idx, rows, horizon)
        cols = self._cols  # numpy views wrapped by torch: no torch indexing ops per batch
        return Batch(
            obs=torch.from_numpy(rows[:, cols["obs"]]),
            actions=torch.from_numpy(rows[:, cols["actions"]]),
            rewards=torch.from_numpy(rows[:, cols["rewards"].start]),
            next_obs=torch.from_numpy(rows[:, cols["next_obs"]]),
            terminated=torch.from_numpy(rows[:, cols["terminated"].start]),
            horizon=torch.from_numpy(horizon),
            weights=torch.from_numpy(weights.astype(np.float32)),
            is_demo=torch.from_numpy(idx < self.n_demo),
            indices=idx,
        )

    def _n_step_rows(self, idx: np.ndarray, rows: np.ndarray, horizon: np.ndarray) -> None:
        """Turn the gathered one-step ``rows`` into n-step ones in place: follow each slot's
        links while its episode goes on, adding ``gamma^k r_{t+k}`` and taking the last
        ``next_obs`` and ``terminated``; ``horizon`` counts the rewards summed."""
        cols = self._cols
        r, term = cols["rewards"].start, cols["terminated"].start
        cur = idx.copy()
        scale = np.ones(idx.size)
        going = idx < self.n_demo if self.n_step_demos_only else np.ones(idx.size, dtype=bool)
        for _ in range(1, self.n_step):
            going &= (rows[:, term] == 0) & (self._next[cur] >= 0)
            rows_on = np.flatnonzero(going)
            nxt = self._next[cur[rows_on]]
            same = self._episode[nxt] == self._episode[cur[rows_on]]
            going[rows_on[~same]] = False
            rows_on, nxt = rows_on[same], nxt[same]
            if not rows_on.size:
                return
            step = self.data.take(nxt, axis=0)
            scale[rows_on] *= self.gamma
            rows[rows_on, r] += scale[rows_on] * step[:, r]
            rows[rows_on, cols["next_obs"]] = step[:, cols["next_obs"]]
            rows[rows_on, term] = step[:, term]
            horizon[rows_on] += 1
            cur[rows_on] = nxt

    def _capped_sample(self, batch_size: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Sampling under ``demo_share_max`` where the cap binds (else ``(None, None)``):
        returns the slots and values proportional to their sampling probabilities."""
        if self.demo_share_max >= 1.0 or not (self.n_demo and self.n_agent):
            return None, None
        total = self.tree.total
        demo_mass = self.tree.total_before(self.n_demo)
        agent_mass = total - demo_mass
        if demo_mass <= self.demo_share_max * total or agent_mass <= 0:
            return None, None
        is_demo = self.rng.random(batch_size) < self.demo_share_max
        u = self.rng.random(batch_size)
        u = np.where(is_demo, u * demo_mass, demo_mass + u * agent_mass)
        idx, values = self.tree.find(u)
        # rounding at the boundary may cross it: the probability follows the slot found
        in_demo = idx < self.n_demo
        scale = np.where(
            in_demo, self.demo_share_max / demo_mass, (1.0 - self.demo_share_max) / agent_mass
        )
        return idx, values * scale

    def column(self, name: str) -> np.ndarray:
        """A view of one stored field over all slots (obs, actions, rewards, ...)."""
        return self.data[:, self._cols[name]]

    def update_priorities(self, indices: np.ndarray, priorities: np.ndarray) -> None:
        """Store raw priorities p_i (eps and, on demonstration slots, the whole eps_D already
        included, as ``updates.priorities`` gives them); sampling uses p^alpha. A demonstration
        slot's eps_D is scaled by its weight from ``select_demos``; a held-out slot stays 0."""
        idx = np.asarray(indices, dtype=np.int64)
        priorities = np.asarray(priorities, dtype=np.float64)
        if idx.shape != priorities.shape:
            raise ReplayError(f"update_priorities: {idx.size} indices, {priorities.size} values")
        if idx.size == 0:
            return
        if self._weighted:
            demo = idx < self.n_demo
            priorities = priorities + demo * (self.eps_demo * (self._bonus[idx] - 1.0))
        top = priorities.max()
        if not (np.isfinite(top) and priorities.min() > 0):  # NaN fails both comparisons
            raise ReplayError("priorities must be finite and > 0")
        if idx.min() < 0 or idx.max() >= len(self):  # filled slots are always [0, len)
            raise ReplayError(f"update_priorities: slot out of range [0, {len(self)})")
        self.max_priority = max(self.max_priority, float(top))
        values = priorities**self.alpha
        if self.n_held_out:
            values[self._held_out[idx]] = 0.0
        self.tree.update(idx, values, checked=False)

    def select_demos(
        self, slots: np.ndarray, keep: np.ndarray, bonus: np.ndarray | None = None
    ) -> None:
        """Which of the (distinct) demonstration ``slots`` sampling may return, and with
        ``bonus`` the weight on ``eps_demo`` of each from its next priority update on.

        A slot not kept gets priority 0 and keeps it through later updates; one kept again
        starts at the maximum priority, as a new arrival does (its earlier one is gone).
        """
        slots = np.asarray(slots, dtype=np.int64)
        keep = np.asarray(keep, dtype=bool)
        if slots.shape != keep.shape or slots.ndim != 1:
            raise ReplayError(f"select_demos: {slots.shape} slots, {keep.shape} keep flags")
        if slots.size and (slots.min() < 0 or slots.max() >= self.n_demo):
            raise ReplayError(f"select_demos: demonstration slots are [0, {self.n_demo})")
        if bonus is not None:
            bonus = np.asarray(bonus, dtype=np.float64)
            if bonus.shape != slots.shape or not np.all(np.isfinite(bonus)) or np.any(bonus < 0):
                raise ReplayError("select_demos: one finite bonus weight >= 0 per slot")
            self._bonus[slots] = bonus
            self._weighted = self._weighted or bool(np.any(bonus != 1.0))
        was_out = self._held_out[slots]
        back = slots[keep & was_out]
        out = slots[~keep]
        self._held_out[slots] = ~keep
        self.n_held_out += int(np.count_nonzero(~keep & ~was_out)) - back.size
        self.tree.update(out, np.zeros(out.size), checked=False)
        self.tree.update(back, np.full(back.size, self.max_priority**self.alpha), checked=False)

    def demo_share(self) -> float:
        return self.n_demo / len(self) if len(self) else 0.0

    # -- internals -------------------------------------------------------------------------

    def _checked(
        self, obs, actions, rewards, next_obs, terminated, is_demo
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        fields = {
            "obs": np.asarray(obs, dtype=np.float32),
            "actions": np.asarray(actions, dtype=np.float32),
            "rewards": np.asarray(rewards, dtype=np.float32),
            "next_obs": np.asarray(next_obs, dtype=np.float32),
            "terminated": np.asarray(terminated, dtype=bool).astype(np.float32),
        }
        is_demo = np.asarray(is_demo, dtype=bool)
        n = fields["obs"].shape[0] if fields["obs"].ndim == 2 else -1
        widths = {name: cols.stop - cols.start for name, cols in self._cols.items()}
        for name, arr in [*fields.items(), ("is_demo", is_demo)]:
            shape = (n,) if name in ("rewards", "terminated", "is_demo") else (n, widths[name])
            if arr.shape != shape:
                raise ReplayError(f"replay add: {name} has shape {arr.shape}, expected {shape}")
            if not np.all(np.isfinite(arr)):
                raise ReplayError(f"replay add: {name} holds NaN or inf")
        return fields, is_demo

    def _demo_slots(self, n: int) -> np.ndarray:
        """Grow the demo region by ``n`` slots and return them, keeping the agent steps there.

        Before the ring has wrapped, the agent steps in those slots (the oldest ones) move to
        the free end of the ring, so nothing is lost while there is room (the price: those few
        steps are overwritten a little later than strict FIFO order would have it); once the
        ring is full, the steps in those slots are evicted, as any agent step would be.
        """
        if self.n_demo + n > self.capacity:
            raise ReplayError(
                f"replay buffer of {self.capacity} slots cannot hold {self.n_demo + n} "
                f"demonstrations; raise buffer_size"
            )
        old, ring_before = self.n_demo, self.capacity - self.n_demo
        was_full = self.n_agent == ring_before
        self.n_demo += n
        ring_after = self.capacity - self.n_demo
        if not was_full:
            displaced = min(n, self.n_agent)
            survivors = self.n_agent - displaced  # already start at the new n_demo
            dst = self.n_demo + survivors
            moved = min(displaced, self.capacity - dst)
            if moved:
                src = np.arange(old, old + moved)
                dst_slots = np.arange(dst, dst + moved)
                self.data[dst_slots] = self.data[src]
                if self.n_step > 1:
                    self._move_links(src, dst_slots)
                self.tree.update(dst_slots, self.tree.get(src), checked=False)
            self.n_agent = survivors + moved
        else:
            self.n_agent = ring_after
        if self.n_agent < ring_after:
            self._ptr = self.n_demo + self.n_agent
        elif was_full:  # ptr marks the oldest step; keep it unless a demo took its slot
            self._ptr = max(self._ptr, self.n_demo) if ring_after else self.n_demo
        else:  # the moved steps just filled the ring: overwrite from its start
            self._ptr = self.n_demo
        return np.arange(old, self.n_demo)

    def _agent_slots(self, n: int) -> np.ndarray:
        ring = self.capacity - self.n_demo
        if ring <= 0:
            raise ReplayError(
                f"replay buffer of {self.capacity} slots is full of demonstrations; "
                f"no room for agent steps; raise buffer_size"
            )
        if n > ring:  # only the newest `ring` steps of this call can survive
            raise ReplayError(
                f"replay add: {n} agent steps in one call exceed the ring of "
                f"{ring} slots; add them in smaller chunks"
            )
        offsets = (self._ptr - self.n_demo + np.arange(n)) % ring
        slots = self.n_demo + offsets
        self._ptr = self.n_demo + (self._ptr - self.n_demo + n) % ring
        self.n_agent = min(ring, self.n_agent + n)
        return slots

    def _write(self, slots: np.ndarray, rows: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        for name, values in fields.items():
            self.data[slots, self._cols[name]] = values[rows].reshape(rows.size, -1)
        self.tree.update(slots, np.full(slots.size, self.max_priority**self.alpha))
        self._next[slots] = -1
        self._episode[slots] = _NO_EPISODE

    def _move_links(self, src: np.ndarray, dst: np.ndarray) -> None:
        """Steps copied from the contiguous slots ``src`` to ``dst`` keep their links, and
        links and episode tails that pointed into ``src`` follow them."""
        self._next[dst] = self._next[src]
        self._episode[dst] = self._episode[src]
        old, shift = int(src[0]), int(dst[0] - src[0])
        into = (self._next >= old) & (self._next < old + src.size)
        self._next[into] += shift
        self._tail = {
            ep: slot + shift if old <= slot < old + src.size else slot
            for ep, slot in self._tail.items()
        }

    def _link(self, slots: np.ndarray, episode_ids: np.ndarray, terminated: np.ndarray) -> None:
        """Link each new step (in call order) to the previous step of its episode, if that
        slot still holds the episode; an episode that terminated has no next step."""
        self._episode[slots] = episode_ids
        for slot, episode, ended in zip(
            slots.tolist(), episode_ids.tolist(), terminated.tolist(), strict=True
        ):
            prev = self._tail.pop(episode, None)
            if prev is not None and self._episode[prev] == episode:
                self._next[prev] = slot
            if not ended:
                self._tail[episode] = slot


_NO_EPISODE = np.iinfo(np.int64).min
"""The episode of a slot written without ``episode_ids`` (never linked)."""


def _columns(obs_dim: int, act_dim: int) -> dict[str, slice]:
    widths = {
        "obs": obs_dim,
        "actions": act_dim,
        "rewards": 1,
        "next_obs": obs_dim,
        "terminated": 1,
    }
    cols, start = {}, 0
    for name, width in widths.items():
        cols[name] = slice(start, start + width)
        start += width
    return cols
