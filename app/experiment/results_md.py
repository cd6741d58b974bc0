"""Writes ``docs/results/<world>.md``: the command, commit and machine, the definitions, the
headline table against the targets, per-seed details, and the figures."""

from __future__ import annotations

import statistics
from pathlib import Path

from app.experiment.report import METHODS, ReportConfig, RunRecord, Summary

TARGET_RATIO = 0.2
TARGET_STEPS = 25_000
TARGET_WALL_S = 15 * 60


def _fmt(value, digits: int = 1, unit: str = "") -> str:
    if value is None:
        return "not reached"
    return f"{value:,.{digits}f}{unit}" if isinstance(value, float) else f"{value:,}{unit}"


def _unfinished(runs: list[RunRecord]) -> list[str]:
    """A warning paragraph when some runs stopped short: their curves end early."""
    short = [r for r in runs if r.status != "finished"]
    if not short:
        return []
    names = ", ".join(
        f"{r.preset} seed {r.seed} (run {r.run_id}, {r.status} at step "
        f"{r.reward[-1][0] if r.reward else 0:,})"
        for r in short
    )
    return [f"**Not every run finished**: {names}. Their curves end where they stopped.", ""]


def render(
    *,
    world: str,
    mode: str,
    command: str,
    machine: str,
    measured: str,
    demos: int,
    summary: Summary,
    runs: list[RunRecord],
    figures: list[Path],
    report: ReportConfig,
) -> str:
    seeds = sorted({r.seed for r in runs})
    missions = max((e["missions"] for r in runs for e in r.evals), default=0)
    lines = [
        f"# Results: {world}",
        "",
        f"Mode: **{mode}**. Command: `{command}`  ",
        f"Machine: {machine}  ",
        f"Measured: {measured}. Seeds: {len(seeds)} ({', '.join(map(str, seeds))}). "
        f"Demonstrations: {demos} scripted steps recorded through the game websocket "
        "(the stand-in for the paper's human players; labelled `scripted`).",
        "",
        "Definitions: *plateau* is the best level plain ddpg reaches (the peak of its seed-mean "
        "4000-step windowed step reward; DDPG often falls back after it, so its final level is not "
        f"what it can reach); a method *reaches* it at the first step (from step {report.reach_min_step:,} "
        f"on) its seed-mean curve is within {report.reach_tolerance:.0%} "
        "of the span of ddpg's curve below the plateau; *collision-free* is the first evaluation "
        f"({missions} seeded missions, laser noise off, deterministic actor) with no collision "
        "(a robot that stands still passes it too, so the arrivals stand beside it); wall-clock "
        "counts from the run's creation, with the runs sharing the machine as listed above.",
        "",
        *_unfinished(runs),
        "## Headline",
        "",
        "| figure | ddpg | ddpgfd | target | met |",
        "|---|---|---|---|---|",
    ]
    reach = summary.steps_to_reach
    ratio_ok = summary.ratio is not None and summary.ratio <= TARGET_RATIO
    lines.append(
        f"| steps to reach ddpg's plateau ({_fmt(summary.threshold, 2)} per step) | "
        f"{_fmt(reach['ddpg'])} | {_fmt(reach['ddpgfd'])} | ratio <= {TARGET_RATIO} "
        f"(ratio: {_fmt(summary.ratio, 2)}) | {'yes' if ratio_ok else 'no'} |"
    )
    free = summary.collision_free

    def median_of(found_by_seed: dict[str, list], method: str, key: str):
        """Median over seeds, or None unless every seed got there."""
        found = [e[key] for e in found_by_seed[method] if e is not None]
        if len(found) < len(found_by_seed[method]) or not found:
            return None
        return statistics.median(found)

    steps_fd, wall_fd = median_of(free, "ddpgfd", "step"), median_of(free, "ddpgfd", "wall_s")
    free_ok = steps_fd is not None and steps_fd <= TARGET_STEPS and wall_fd <= TARGET_WALL_S
    lines.append(
        f"| first evaluation with no collision in its {missions} missions, median step over seeds | "
        f"{_fmt(median_of(free, 'ddpg', 'step'))} | {_fmt(steps_fd)} | <= {TARGET_STEPS:,} steps | "
        f"{'yes' if steps_fd is not None and steps_fd <= TARGET_STEPS else 'no'} |"
    )
    lines.append(
        f"| wall-clock to that evaluation, median | "
        f"{_fmt(median_of(free, 'ddpg', 'wall_s'), 0, ' s')} | "
        f"{_fmt(wall_fd, 0, ' s')} | <= {TARGET_WALL_S} s | {'yes' if free_ok else 'no'} |"
    )
    arrived = summary.all_arrived
    lines.append(
        f"| first evaluation where all {missions} missions arrived, median step | "
        f"{_fmt(median_of(arrived, 'ddpg', 'step'))} | "
        f"{_fmt(median_of(arrived, 'ddpgfd', 'step'))} | | |"
    )
    for key, label in (
        ("smoothness", "smoothness at the last evaluation, mean abs dw (rad/s per step)"),
        ("arrivals", "arrivals at the last evaluation, mean over seeds"),
    ):
        vals = {
            m: [e[key] for e in summary.final_eval[m] if e is not None and e.get(key) is not None]
            for m in METHODS
        }
        cells = [_fmt(statistics.mean(v), 3) if v else "n/a" for v in vals.values()]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | | |")
    lines += [
        "",
        "## Per seed",
        "",
        "| method | seed | run | first collision-free step | wall-clock | "
        "last eval: arrivals / collisions / timeouts |",
        "|---|---|---|---|---|---|",
    ]
    for m in METHODS:
        for run, first, last in zip(
            sorted((r for r in runs if r.preset == m), key=lambda r: r.seed),
            free[m],
            summary.final_eval[m],
            strict=True,
        ):
            tail = (
                "n/a"
                if last is None
                else f"{last['arrivals']} / {last['collisions']} / {last['timeouts']}"
            )
            lines.append(
                f"| {m} | {run.seed} | {run.run_id} | {_fmt(first and first['step'])} | "
                f"{_fmt(first and first['wall_s'], 0, ' s')} | {tail} |"
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"
