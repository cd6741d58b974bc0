"""The experiment's figures as PNG, after the paper's figures 6 and 7 (reward and Q against
steps, mean over seeds with their spread) plus evaluation collisions against steps, and the
first steps of training seen from the learner's side (Q on demonstrated against the actor's
actions, the critic's loss on each kind of row, the actor's saturation): where an early
collapse of the demonstration methods would show."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from app.experiment.report import METHODS, RunRecord, Summary, band  # noqa: E402

LABELS = {
    "ddpg": "DDPG (uniform replay, no demos)",
    "ddpgfd": "DDPG + PER + demos",
    "td3": "TD3 (uniform replay, no demos)",
    "td3fd": "TD3 + PER + demos",
}
"""Legend text of the default methods; a variant is labelled with its name."""
EARLY_STEPS = 8000
"""The collapse figure's horizon."""
METHOD_COLOURS = dict(zip(METHODS, ("tab:blue", "tab:red", "tab:green", "tab:purple"), strict=True))
"""A default method's colour, the same on every page (ddpg blue, ddpgfd red)."""
VARIANT_COLOURS = ("tab:orange", "tab:cyan", "tab:pink", "tab:olive", "tab:brown")
"""The variants' colours, in the page's order; none is a default method's, so a page of
variants alone (``--methods none``) does not draw its first variant in ddpg's blue."""


def _styles(methods: list[str]) -> dict[str, tuple[str, str]]:
    """(colour, label) per method, in the summary's order."""
    variants = [m for m in methods if m not in METHOD_COLOURS]
    colours = {m: VARIANT_COLOURS[i % len(VARIANT_COLOURS)] for i, m in enumerate(variants)}
    return {m: (METHOD_COLOURS.get(m) or colours[m], LABELS.get(m, m)) for m in methods}


def write_figures(world: str, summary: Summary, runs: list[RunRecord], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        _curve(world, summary, "reward", "mean step reward (4000-step window)", out),
        _curve(world, summary, "q", "mean Q", out),
        _collisions(world, summary, runs, out),
        _collapse(world, summary, runs, out),
    ]


def _curve(world: str, summary: Summary, key: str, ylabel: str, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    styles = _styles(summary.methods)
    for m, (color, label) in styles.items():
        b = summary.bands[m][key]
        ax.plot(b.steps, b.mean, color=color, label=label)
        ax.fill_between(b.steps, b.low, b.high, color=color, alpha=0.2, linewidth=0)
    if key == "reward" and summary.own is not None:  # a guide drove the rest of its missions
        for m, b in summary.own.bands.items():
            color, label = styles[m]
            ax.plot(b.steps, b.mean, color=color, ls="--", label=f"{label}: actor's own missions")
    if key == "reward" and summary.threshold is not None:
        ax.axhline(
            summary.threshold, color="grey", ls="--", lw=1, label="ddpg plateau (reach level)"
        )
    ax.set(xlabel="environment steps", ylabel=ylabel, title=f"{world}: {ylabel}")
    return _save(fig, ax, out / f"{world}_{key}.png")


def _collisions(world: str, summary: Summary, runs: list[RunRecord], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for m, (color, label) in _styles(summary.methods).items():
        for i, run in enumerate(r for r in runs if r.method == m):
            evals = sorted(run.evals, key=lambda e: e["step"])
            ax.plot(
                [e["step"] for e in evals],
                [e["collisions"] for e in evals],
                marker="o",
                ms=3,
                color=color,
                alpha=0.7,
                label=label if i == 0 else None,
            )
    ax.set(
        xlabel="environment steps",
        ylabel="collisions in the mission set",
        title=f"{world}: evaluation collisions (one line per seed)",
    )
    return _save(fig, ax, out / f"{world}_collisions.png")


def _collapse(world: str, summary: Summary, runs: list[RunRecord], out: Path) -> Path:
    """Four panels over the first :data:`EARLY_STEPS` steps, seed means: Q(s, a) of the
    demonstrated action (solid) against Q(s, pi(s)) on the same states (dashed); the critic's
    loss on demonstration (solid) and agent rows (dashed); the actor's saturated share; the
    actor's distance from the demonstrated actions (whether a cloned actor drifts, and when)."""
    grid = np.linspace(0, EARLY_STEPS, 80)
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    panels = (
        (axes[0], (("q_demo", "-"), ("q_pi_demo", "--")), "Q on demonstrated states"),
        (axes[1], (("critic_loss_demo", "-"), ("critic_loss_agent", "--")), "critic loss"),
        (axes[2], (("actor_saturation", "-"),), "share of saturated actor outputs"),
        (axes[3], (("actor_demo_gap", "-"),), "|pi(s) - a|^2 on demonstrated states"),
    )
    for m, (color, label) in _styles(summary.methods).items():
        mine = [r for r in runs if r.method == m]
        for ax, keys, _ in panels:
            for key, ls in keys:
                series = [r.collapse.get(key, []) for r in mine]
                if not any(series):
                    continue
                b = band(series, grid)
                ax.plot(b.steps, b.mean, color=color, ls=ls, label=f"{label}: {key}")
    for ax, _, title in panels:
        ax.set(xlabel="environment steps", title=title)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6, loc="best")
    axes[1].set_yscale("symlog")
    fig.suptitle(f"{world}: the first {EARLY_STEPS:,} steps from the learner's side")
    fig.tight_layout()
    path = out / f"{world}_early.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _save(fig, ax, path: Path) -> Path:
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
