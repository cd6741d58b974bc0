"""``navcoach bench learner``: gradient updates/s and prioritized-replay throughput.

(About 480 lines because each measured path sits beside its plain-PyTorch baseline here, so a
reader checks that the two do the same work on one screen.)

Each figure is measured beside its baseline in the same run, on the same data:
- updates/s of :meth:`DDPGAgent.update` (which also computes the new priorities) against a
  straightforward PyTorch DDPG update of the same networks (CleanRL style: textbook
  ``nn.Sequential`` actor and a critic that concatenates ``[h, a]``, holding the agent's own
  weights; plain Adam, a Python loop for the soft update, actor loss backpropagated through
  the unfrozen critic), and against that same baseline extended with the DDPGfD priority by
  ``autograd.grad``; the ``td3fd`` update (fast path and autograd path) against a plain
  PyTorch TD3 update (CleanRL style, the same class with TD3's switches on); and, for
  ``update_precision='bfloat16'``, the navcoach update in bfloat16 against the plain one in
  float32 and under ``torch.autocast(bfloat16)`` (the straightforward way to the same
  hardware);
- PER sample + priority update at capacity 1,000,000 in transitions/s, against the released
  code's approach (``np.random.choice`` over the renormalised ``p^alpha`` array).
Beside the rates, the products' operation counts of both updates (:func:`product_flops`) say how
much of a speed-up comes from multiplying less.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch

from app.game.layout import ACT_DIM, OBS_DIM
from app.learner import backprop
from app.learner.config import LearnerConfig, preset_config
from app.learner.ddpg import DDPGAgent
from app.learner.networks import Actor, Critic
from app.learner.replay import Batch, ReplayBuffer
from app.learner.updates import target_action, td_target

UPDATE_TARGET = 1.3
TD3_TARGET = 1.2
TD3_VARIANTS = (
    "td3fd",
    "td3fd_autograd",
    "td3fd_layer_norm",
    "td3fd_bf16",
    "plain_td3",
    "plain_td3_autocast",
)
PER_TARGET = 1_000_000.0
PER_CAPACITY = 1_000_000
QUICK_CAPACITY = 100_000
WARMUP_CALLS = 3


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--learner-batches",
        type=int,
        nargs="+",
        default=[256, 512],
        help="batch sizes for the update benchmark (learner)",
    )
    parser.add_argument(
        "--learner-seconds", type=float, default=8.0, help="seconds per measured variant (learner)"
    )
    parser.add_argument(
        "--learner-rounds",
        type=int,
        default=3,
        help="alternating rounds per variant; the best round counts (learner)",
    )
    parser.add_argument(
        "--learner-threads",
        type=int,
        default=1,
        help="torch intra-op threads, as the learner runs by default (learner)",
    )


class PlainActor(torch.nn.Module):
    """The paper's actor as a tutorial writes it (out-of-place ReLUs)."""

    def __init__(self, actor: Actor):
        super().__init__()
        layers = [copy.deepcopy(m) for m in actor.body if isinstance(m, torch.nn.Linear)]
        self.body = torch.nn.Sequential(
            *(m for layer in layers[:-1] for m in (layer, torch.nn.ReLU())), layers[-1]
        )

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = self.body(obs)
        return torch.cat([torch.sigmoid(z[..., :1]), torch.tanh(z[..., 1:])], dim=-1)


class PlainCritic(torch.nn.Module):
    """The paper's critic as a tutorial writes it: the second layer is one ``Linear`` of the
    concatenation ``[h, a]``, holding ``critic``'s two merge matrices side by side."""

    def __init__(self, critic: Critic):
        super().__init__()
        hidden, act_dim = critic.merge_state.in_features, critic.merge_action.in_features
        self.state_in = copy.deepcopy(critic.state_in)
        self.merge = torch.nn.Linear(hidden + act_dim, hidden)
        with torch.no_grad():
            self.merge.weight.copy_(
                torch.cat([critic.merge_state.weight, critic.merge_action.weight], dim=1)
            )
            self.merge.bias.copy_(critic.merge_state.bias)
        self.third = copy.deepcopy(critic.third)
        self.q_out = copy.deepcopy(critic.q_out)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.state_in(obs))
        h = torch.relu(self.merge(torch.cat([h, action], dim=-1)))
        return self.q_out(torch.relu(self.third(h))).squeeze(-1)


class Baseline:
    """The update as most tutorials write it (CleanRL's ``ddpg_continuous_action.py`` and, with
    the agent's TD3 switches on, ``td3_continuous_action.py``), on the same networks and
    optimiser settings: autograd, plain Adam, the actor loss backpropagated through the
    unfrozen first critic, a Python loop for the soft update."""

    def __init__(self, agent: DDPGAgent, with_priorities: bool, autocast: bool = False):
        self.cfg = agent.config
        self.autocast = autocast
        self.actor = PlainActor(agent.actor)
        self.critics = [PlainCritic(c) for c in agent.critics]
        self.actor_target = PlainActor(agent.actor_target).requires_grad_(False)
        self.critic_targets = [PlainCritic(c).requires_grad_(False) for c in agent.critic_targets]
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=self.cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(
            [p for c in self.critics for p in c.parameters()], lr=self.cfg.critic_lr
        )
        self.with_priorities = with_priorities
        self.updates = 0

    def update(self, batch: Batch) -> np.ndarray | None:
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.autocast):
            return self._update(batch)

    def _update(self, batch: Batch) -> np.ndarray | None:
        cfg = self.cfg
        with torch.no_grad():
            next_pi = target_action(self.actor_target(batch.next_obs), cfg)
            next_q = torch.min(
                torch.stack([c(batch.next_obs, next_pi) for c in self.critic_targets]), 0
            ).values
            target = td_target(batch.rewards, next_q, batch.terminated, batch.horizon, cfg.gamma)
        actions = batch.actions.clone().requires_grad_(self.with_priorities)
        qs = [c(batch.obs, actions) for c in self.critics]
        prio = None
        if self.with_priorities:  # the same priority as DDPGAgent, the obvious way
            (grad_a,) = torch.autograd.grad(qs[0].sum(), actions, retain_graph=True)
            td = (target - qs[0]).detach()
            prio = (
                (
                    td.square()
                    + cfg.per_lambda * grad_a.square().sum(-1)
                    + cfg.per_eps
                    + cfg.per_eps_demo * batch.is_demo.float()
                )
                .double()
                .numpy()
            )
        critic_loss = sum((batch.weights * (target - q).square()).mean() for q in qs)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        self.updates += 1
        if (self.updates - 1) % cfg.policy_delay:
            return prio
        actor_loss = -self.critics[0](batch.obs, self.actor(batch.obs)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            pairs = [
                (self.actor, self.actor_target),
                *zip(self.critics, self.critic_targets, strict=False),
            ]
            for net, tgt in pairs:
                for p, tp in zip(net.parameters(), tgt.parameters(), strict=True):
                    tp.data.copy_(cfg.tau * p.data + (1 - cfg.tau) * tp.data)
        return prio


def _random_batch(batch_size: int, rng: np.random.Generator) -> Batch:
    return Batch(
        obs=torch.from_numpy(rng.random((batch_size, OBS_DIM), dtype=np.float32)),
        actions=torch.from_numpy(rng.uniform(-1, 1, (batch_size, ACT_DIM)).astype(np.float32)),
        rewards=torch.from_numpy(rng.normal(size=batch_size).astype(np.float32)),
        next_obs=torch.from_numpy(rng.random((batch_size, OBS_DIM), dtype=np.float32)),
        terminated=torch.from_numpy((rng.random(batch_size) < 0.05).astype(np.float32)),
        horizon=torch.ones(batch_size),
        weights=torch.from_numpy(rng.uniform(0.5, 1, batch_size).astype(np.float32)),
        is_demo=torch.from_numpy(rng.random(batch_size) < 0.2),
        indices=np.arange(batch_size),
    )


class Rate(NamedTuple):
    cpu: float
    """Calls per second of this process's CPU time: robust to other users of the machine."""
    wall: float
    """Calls per wall-clock second: what a user sees, lower whenever the cores are shared."""


def _rate(fn: Callable[[], object], seconds: float) -> Rate:
    """Calls per CPU second and per wall second of ``fn`` over about ``seconds``."""
    for _ in range(WARMUP_CALLS):
        fn()
    calls, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        fn()
        calls += 1
    wall, cpu = time.perf_counter() - wall0, max(time.process_time() - cpu0, 1e-9)
    return Rate(calls / cpu, calls / wall)


def _best_rates(
    variants: dict[str, Callable[[], object]], seconds: float, rounds: int
) -> dict[str, Rate]:
    """Alternate the variants round by round so that load from other users hits all alike;
    keep each variant's best round."""
    best = {name: Rate(0.0, 0.0) for name in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            r = _rate(fn, seconds / rounds)
            best[name] = Rate(max(best[name].cpu, r.cpu), max(best[name].wall, r.wall))
    return best


def bench_updates(
    batch_size: int, seconds: float, rounds: int, hidden: int = 500
) -> dict[str, Rate]:
    """Each variant on the same batch; every call of a TD3 variant is two updates (one full
    cycle of ``policy_delay`` 2), so its rate counts updates, not calls."""
    config = LearnerConfig(hidden=hidden, batch_size=batch_size)
    td3_config = preset_config("td3fd", hidden=hidden, batch_size=batch_size)
    agent = DDPGAgent(config, seed=0)
    td3 = DDPGAgent(td3_config, seed=0)
    td3_autograd = DDPGAgent(td3_config.replace(fast_path=False), seed=0)
    td3_layer_norm = DDPGAgent(td3_config.replace(critic_layer_norm=True), seed=0)  # autograd
    bf16_agent = DDPGAgent(config.replace(update_precision="bfloat16"), seed=0)
    td3_bf16 = DDPGAgent(td3_config.replace(update_precision="bfloat16"), seed=0)
    # same seed, same starting weights in every variant
    batch = _random_batch(batch_size, np.random.default_rng(0))
    plain = Baseline(agent, with_priorities=False)
    with_prio = Baseline(agent, with_priorities=True)
    autocast = Baseline(agent, with_priorities=False, autocast=True)
    plain_td3 = Baseline(td3, with_priorities=False)
    plain_td3_autocast = Baseline(td3, with_priorities=False, autocast=True)

    def twice(update: Callable[[Batch], object]) -> Callable[[], None]:
        return lambda: (update(batch), update(batch))

    rates = _best_rates(
        {
            "navcoach": lambda: agent.update(batch),
            "navcoach_bf16": lambda: bf16_agent.update(batch),
            "plain": lambda: plain.update(batch),
            "plain_prio": lambda: with_prio.update(batch),
            "plain_autocast": lambda: autocast.update(batch),
            "td3fd": twice(td3.update),
            "td3fd_autograd": twice(td3_autograd.update),
            "td3fd_layer_norm": twice(td3_layer_norm.update),
            "td3fd_bf16": twice(td3_bf16.update),
            "plain_td3": twice(plain_td3.update),
            "plain_td3_autocast": twice(plain_td3_autocast.update),
        },
        seconds,
        rounds,
    )
    return {
        name: Rate(2 * r.cpu, 2 * r.wall) if name in TD3_VARIANTS else r
        for name, r in rates.items()
    }


def product_flops(batch_size: int, hidden: int = 500) -> dict[str, int]:
    """Floating-point operations in the matrix products (``torch.utils.flop_counter``) of one
    DDPG update and one two-step TD3 cycle, navcoach's and the plain baseline's, on the same
    networks and batch: what the hand-written passes leave out, and so the speed-up that
    fewer products alone allow (the rest of a measured one is overhead)."""
    from torch.utils.flop_counter import FlopCounterMode

    batch = _random_batch(batch_size, np.random.default_rng(0))
    agent = DDPGAgent(LearnerConfig(hidden=hidden, batch_size=batch_size), seed=0)
    td3 = DDPGAgent(preset_config("td3fd", hidden=hidden, batch_size=batch_size), seed=0)
    updates = {
        "navcoach": (agent.update, 1),
        "plain": (Baseline(agent, with_priorities=False).update, 1),
        "td3fd": (td3.update, 2),
        "plain_td3": (Baseline(td3, with_priorities=False).update, 2),
    }
    flops = {}
    for name, (update, calls) in updates.items():
        with FlopCounterMode(display=False) as counter:
            for _ in range(calls):
                update(batch)
        flops[name] = counter.get_total_flops()
    return flops


def _filled_buffer(capacity: int, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(capacity, alpha=0.3, eps_demo=0.4, seed=seed)
    chunk = 100_000
    for start in range(0, capacity, chunk):
        n = min(chunk, capacity - start)
        obs = rng.random((n, OBS_DIM), dtype=np.float32)
        buf.add(
            obs,
            rng.random((n, ACT_DIM), dtype=np.float32),
            rng.random(n, dtype=np.float32),
            obs,
            np.zeros(n, bool),
            rng.random(n) < 0.01,
        )
    buf.update_priorities(np.arange(capacity), rng.uniform(0.2, 5.0, capacity))
    return buf


def bench_per(
    capacity: int, batch_size: int, seconds: float, rounds: int, buf: ReplayBuffer
) -> dict[str, float]:
    rng = np.random.default_rng(1)
    new_p = rng.uniform(0.2, 5.0, batch_size)
    flat = rng.uniform(0.2, 5.0, capacity)

    def navcoach() -> None:
        batch = buf.sample(batch_size, beta=0.6)
        buf.update_priorities(batch.indices, new_p)

    def released() -> None:  # O(N) per sample, as in the released code
        probs = flat**0.3
        probs /= probs.sum()
        idx = rng.choice(capacity, batch_size, p=probs)
        weights = (capacity * probs[idx]) ** -0.6
        weights /= weights.max()
        _ = buf.data.take(idx, axis=0)  # the same gather navcoach's sample does
        flat[idx] = new_p

    rates = _best_rates({"navcoach": navcoach, "released": released}, seconds, rounds)
    return {k: Rate(v.cpu * batch_size, v.wall * batch_size) for k, v in rates.items()}


def run_bench(args: argparse.Namespace) -> str:
    seconds = args.learner_seconds / (4 if args.quick else 1)
    rounds = args.learner_rounds
    threads_before = torch.get_num_threads()
    torch.set_num_threads(args.learner_threads)
    try:
        return _report(args, seconds, rounds)
    finally:
        torch.set_num_threads(threads_before)


def _cell(r: dict[str, Rate], name: str) -> str:
    return f"{r[name].cpu:.1f} ({r[name].wall:.1f})"


def _ratio(r: dict[str, Rate], name: str, baseline: str) -> str:
    return f"{r[name].cpu / r[baseline].cpu:.2f}x"


def _report(args: argparse.Namespace, seconds: float, rounds: int) -> str:
    lines = [
        f"torch {torch.__version__}, {torch.get_num_threads()} intra-op thread(s) (the "
        f"learner's default); actor and critic 3 x 500, Adam. Each variant is timed in "
        f"{rounds} alternating rounds and its best round is kept. Rates per CPU-second of the "
        f"benchmark process come first (other users of this shared machine do not change "
        f"them); per wall-clock second in brackets.",
        "",
        "Gradient updates per second, same networks, same batch, same run. In float32, the "
        "learner's default (`update_precision`), against the issue's target:",
        "",
        "| batch | navcoach update (incl. priorities) | plain DDPG update | speed-up "
        f"| target >= {UPDATE_TARGET}x vs plain | plain + priorities by autograd.grad "
        "| speed-up |",
        "|---:|---:|---:|---:|---|---:|---:|",
    ]
    results = {bs: bench_updates(bs, seconds, rounds) for bs in args.learner_batches}
    for bs, r in results.items():
        met = "met" if r["navcoach"].cpu / r["plain"].cpu >= UPDATE_TARGET else "NOT met"
        lines.append(
            f"| {bs} | {_cell(r, 'navcoach')} | {_cell(r, 'plain')} "
            f"| {_ratio(r, 'navcoach', 'plain')} | {met} | {_cell(r, 'plain_prio')} "
            f"| {_ratio(r, 'navcoach', 'plain_prio')} |"
        )
    lines += [
        "",
        "TD3 (twin critics, target smoothing, actor and targets every second step; "
        "updates per second over whole two-step cycles): the `td3fd` update on the fast path "
        "and on the autograd path (both with priorities), against a plain PyTorch TD3 update "
        "(CleanRL's td3_continuous_action.py, no priorities); last, `td3fd` with "
        "`critic_layer_norm=true`, which takes the autograd path:",
        "",
        "| batch | td3fd, fast path | td3fd, autograd path | plain TD3 | fast vs plain "
        f"| target >= {TD3_TARGET}x | autograd vs plain | td3fd + critic LayerNorm "
        "| LayerNorm vs plain |",
        "|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for bs, r in results.items():
        met = "met" if r["td3fd"].cpu / r["plain_td3"].cpu >= TD3_TARGET else "NOT met"
        lines.append(
            f"| {bs} | {_cell(r, 'td3fd')} | {_cell(r, 'td3fd_autograd')} "
            f"| {_cell(r, 'plain_td3')} | {_ratio(r, 'td3fd', 'plain_td3')} | {met} "
            f"| {_ratio(r, 'td3fd_autograd', 'plain_td3')} | {_cell(r, 'td3fd_layer_norm')} "
            f"| {_ratio(r, 'td3fd_layer_norm', 'plain_td3')} |"
        )
    lines += [
        "",
        "Floating-point operations in the matrix products (counted by "
        "`torch.utils.flop_counter`), per update (DDPG) and per two-step cycle (TD3), in "
        "GFLOP: the plain update's over navcoach's is the speed-up that fewer products alone "
        "allow; the rest of a measured speed-up is overhead (autograd's bookkeeping, the "
        "optimiser, elementwise kernels), which weighs less as the batch grows:",
        "",
        "| update | batch | navcoach | plain | plain / navcoach |",
        "|---|---:|---:|---:|---:|",
    ]
    for bs in args.learner_batches:
        f = product_flops(bs)
        for name, ours, plain in (
            ("DDPG", "navcoach", "plain"),
            ("TD3 (`td3fd`)", "td3fd", "plain_td3"),
        ):
            lines.append(
                f"| {name} | {bs} | {f[ours] / 1e9:.2f} | {f[plain] / 1e9:.2f} "
                f"| {f[plain] / f[ours]:.2f}x |"
            )
    lines += [
        "",
        "With `update_precision=bfloat16` (the large products' factors rounded to bfloat16, "
        "float32 everywhere else), against the plain update in float32 and under "
        "`torch.autocast('cpu', torch.bfloat16)`; this CPU multiplies bfloat16 in hardware "
        f"(AMX or AVX512-BF16): {'yes' if backprop.native_bfloat16() else 'no, it emulates it'}:",
        "",
        "| update | batch | navcoach, bfloat16 products | speed-up vs plain float32 "
        "| plain update under autocast | speed-up vs plain float32 "
        "| navcoach bfloat16 vs plain autocast |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for bs, r in results.items():
        for name, ours, plain in (
            ("DDPG", "navcoach_bf16", "plain"),
            ("TD3 (`td3fd`)", "td3fd_bf16", "plain_td3"),
        ):
            auto = f"{plain}_autocast"
            lines.append(
                f"| {name} | {bs} | {_cell(r, ours)} | {_ratio(r, ours, plain)} "
                f"| {_cell(r, auto)} | {_ratio(r, auto, plain)} | {_ratio(r, ours, auto)} |"
            )
    capacity = QUICK_CAPACITY if args.quick else PER_CAPACITY
    buf = _filled_buffer(capacity)
    lines += [
        "",
        f"Prioritized replay at capacity {capacity:,} (1% demonstrations): sample (indices, "
        f"importance weights, gathered transitions as tensors) + priority update, "
        f"transitions per second:",
        "",
        "| batch | navcoach sum tree | released code (np.random.choice, O(N)) | speed-up "
        f"| target >= {PER_TARGET:,.0f}/s |",
        "|---:|---:|---:|---:|---|",
    ]
    for bs in args.learner_batches:
        r = bench_per(capacity, bs, seconds, rounds, buf)
        met = "met" if r["navcoach"].cpu >= PER_TARGET else "NOT met"
        lines.append(
            f"| {bs} | {r['navcoach'].cpu:,.0f} ({r['navcoach'].wall:,.0f}) "
            f"| {r['released'].cpu:,.0f} ({r['released'].wall:,.0f}) "
            f"| {r['navcoach'].cpu / r['released'].cpu:.0f}x | {met} |"
        )
    lines += [
        "",
        "Reference (REFERENCE.md section 3, measured earlier on this kind of machine, "
        "not in this run): cpprb sample + update_priorities about 820,000/s; a plain "
        "PyTorch DDPG update about 55/s at batch 256 and 30/s at 512 on 2 threads.",
    ]
    return "\n".join(lines)
