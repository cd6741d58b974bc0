"""``navcoach bench sim``: control steps per second of ``NavEnv`` against bare pybullet.

For each world the scripted demonstrator drives seeded episodes through ``NavEnv.step``
(laser noise on, as in training). Each step is repeated in a second client with nothing
but the same wheel command, the same physics substeps and the same ray batch, the
bare cost of the simulation. Physics is deterministic, so the replay follows the same
trajectory, which is checked. The bare twin steps right after each env step, so both see
the same load on a shared machine. The process is pinned to one core.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pybullet
from tqdm import tqdm

from app.game.demonstrator import ScriptedDemonstrator
from app.game.env import NavEnv
from app.game.sim import WHEEL_JOINTS, Simulator
from app.game.worlds import list_worlds

TARGET_STEPS_PER_S = 500.0
TARGET_OVERHEAD = 0.30
"""Largest allowed (env step time - bare time) / bare time."""
DEFAULT_STEPS = 5000
QUICK_STEPS = 800
FIRST_SEED = 0
IDLE_SAMPLE_S = 0.5
"""How long CPU idle time is sampled before choosing the core to pin to."""


@dataclass
class Figures:
    """Seconds summed over all measured control steps of one world."""

    steps: int = 0
    episodes: int = 0
    env_total: float = 0.0
    env_physics: float = 0.0
    env_laser: float = 0.0
    bare_physics: float = 0.0
    bare_laser: float = 0.0
    reset_total: float = 0.0
    replay_matched: bool = True

    @property
    def bare_total(self) -> float:
        return self.bare_physics + self.bare_laser

    @property
    def overhead(self) -> float:
        return self.env_total / self.bare_total - 1.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--sim-steps",
        type=int,
        default=None,
        help=f"control steps measured per world (default {DEFAULT_STEPS}, --quick {QUICK_STEPS})",
    )
    parser.add_argument(
        "--sim-worlds", nargs="+", default=None, help="worlds to measure (default: all)"
    )


def run_bench(args: argparse.Namespace) -> str:
    steps = args.sim_steps or (QUICK_STEPS if args.quick else DEFAULT_STEPS)
    if steps < 1:
        raise ValueError(f"--sim-steps must be >= 1, got {steps}")
    worlds = args.sim_worlds or list_worlds()
    core = _pin_to_one_core()
    results = {world: measure(world, steps) for world in worlds}
    return report(results, core)


def measure(world: str, steps: int) -> Figures:
    """Step the env and, right after each step, its bare twin with the same wheel command."""
    env = NavEnv(world)
    bare = BareTwin(Simulator(env.world, env.config))
    demo = ScriptedDemonstrator()
    fig = Figures()
    clock = time.perf_counter
    progress = tqdm(total=steps, desc=f"bench sim {world}", unit="step", file=sys.stderr)
    try:
        while fig.steps < steps:
            t0 = clock()
            obs, _ = env.reset(seed=FIRST_SEED + fig.episodes)
            fig.reset_total += clock() - t0
            demo.reset()
            bare.start(env.start_pose)
            ended = False
            while not ended and fig.steps < steps:
                action = demo.act(obs)
                t0 = clock()
                obs, _, terminated, truncated, info = env.step(action)
                fig.env_total += clock() - t0
                bare.step(info["executed"], info["pose"])
                fig.steps += 1
                ended = terminated or truncated
            fig.env_physics += env.step_times.physics
            fig.env_laser += env.step_times.laser
            fig.replay_matched &= bare.position() == info["pose"][:2]
            fig.episodes += 1
            progress.update(info["step"])
        fig.bare_physics, fig.bare_laser = bare.physics, bare.laser
    finally:
        progress.close()
        env.close()
        bare.sim.close()
    return fig


class BareTwin:
    """The bare cost: the same wheel command, substeps and ray batch, and nothing else.

    It runs in its own client from the same start, so (physics being deterministic) it
    follows the env's trajectory, which ``measure`` checks at the end of every episode.
    """

    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.physics = self.laser = 0.0
        self._forces = [sim.config.robot.wheel_max_torque] * len(WHEEL_JOINTS)
        self._substeps = range(sim.config.substeps)

    def start(self, pose: tuple[float, float, float]) -> None:
        self.sim.build(pose)

    def step(self, command: tuple[float, float], pose: tuple[float, float, float]) -> None:
        sim, clock = self.sim, time.perf_counter
        client, target = sim.client, sim.wheel_speeds(*command)
        ray_from, ray_to = sim.laser.rays(*pose)  # the env's rays, prepared untimed
        step = client.stepSimulation
        t0 = clock()
        client.setJointMotorControlArray(
            sim.robot,
            sim.wheels,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=target,
            forces=self._forces,
        )
        for _ in self._substeps:
            step()
        t1 = clock()
        client.rayTestBatch(ray_from, ray_to, numThreads=1)
        t2 = clock()
        self.physics += t1 - t0
        self.laser += t2 - t1

    def position(self) -> tuple[float, float]:
        x, y, _ = self.sim.pose()
        return x, y


def report(results: dict[str, Figures], core: str) -> str:
    ms = 1e3
    lines = [
        f"Scripted demonstrator driving `NavEnv` (laser noise on), pinned to {core}; after every",
        "env step a bare pybullet twin repeats it (same wheel command, 24 substeps at 240 Hz and",
        "one 24-ray `rayTestBatch`, nothing else) in a second client of the same process.",
        "Times are per control step; resets are not control steps and are listed apart.",
        "",
        "| world | steps | env steps/s | env physics ms | env laser ms | env rest ms "
        "| bare steps/s | bare physics ms | bare laser ms | env overhead vs bare | reset ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for world, f in results.items():
        n = f.steps
        rest = f.env_total - f.env_physics - f.env_laser
        lines.append(
            f"| {world} | {n} | {n / f.env_total:.0f} | {f.env_physics / n * ms:.3f} "
            f"| {f.env_laser / n * ms:.3f} | {rest / n * ms:.3f} | {n / f.bare_total:.0f} "
            f"| {f.bare_physics / n * ms:.3f} | {f.bare_laser / n * ms:.3f} "
            f"| {f.overhead:+.1%} | {f.reset_total / f.episodes * ms:.1f} |"
        )
    lines += ["", "| target | world | measured | met |", "|---|---|---|---|"]
    for world, f in results.items():
        rate = f.steps / f.env_total
        lines.append(
            f"| >= {TARGET_STEPS_PER_S:.0f} control steps/s on one core | {world} "
            f"| {rate:.0f} | {'yes' if rate >= TARGET_STEPS_PER_S else 'no'} |"
        )
        lines.append(
            f"| env overhead < {TARGET_OVERHEAD:.0%} of bare cost | {world} "
            f"| {f.overhead:+.1%} | {'yes' if f.overhead < TARGET_OVERHEAD else 'no'} |"
        )
    matched = all(f.replay_matched for f in results.values())
    lines += [
        "",
        f"The bare twin ended every episode where the env did (same trajectory): "
        f"{'yes' if matched else 'NO - the comparison is not like for like'}.",
    ]
    return "\n".join(lines)


def _pin_to_one_core() -> str:
    """Pin this process to the idlest allowed CPU, so the figure is a one-core figure."""
    try:
        allowed = sorted(os.sched_getaffinity(0))
        first = _idle_ticks()
        time.sleep(IDLE_SAMPLE_S)
        then = _idle_ticks()
        cpu = max(allowed, key=lambda c: then.get(c, 0) - first.get(c, 0))
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        return "no core (pinning unsupported)"
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return f"CPU {cpu} (the idlest of {len(allowed)}; load average {load})"


def _idle_ticks() -> dict[int, int]:
    """Idle jiffies per CPU from /proc/stat (empty where it cannot be read)."""
    ticks = {}
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            name, *fields = line.split()
            if name.startswith("cpu") and name != "cpu":
                ticks[int(name[3:])] = int(fields[3])
    except (OSError, ValueError, IndexError):
        return {}
    return ticks
