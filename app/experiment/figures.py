"""The experiment's figures as PNG, after the paper's figures 6 and 7 (reward and Q against
steps, mean over seeds with their spread) plus evaluation collisions against steps."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from app.experiment.report import RunRecord, Summary  # noqa: E402

LABELS = {"ddpg": "DDPG (uniform replay, no demos)", "ddpgfd": "DDPG + PER + demos"}
"""Legend text of the paper's two methods; a variant is labelled with its name."""
PALETTE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _styles(methods: list[str]) -> dict[str, tuple[str, str]]:
    """(colour, label) per method, in the summary's order (ddpg blue, ddpgfd red)."""
    return {m: (PALETTE[i % len(PALETTE)], LABELS.get(m, m)) for i, m in enumerate(methods)}


def write_figures(world: str, summary: Summary, runs: list[RunRecord], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    return [
        _curve(world, summary, "reward", "mean step reward (4000-step window)", out),
        _curve(world, summary, "q", "mean Q", out),
        _collisions(world, summary, runs, out),
    ]


def _curve(world: str, summary: Summary, key: str, ylabel: str, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for m, (color, label) in _styles(summary.methods).items():
        b = summary.bands[m][key]
        ax.plot(b.steps, b.mean, color=color, label=label)
        ax.fill_between(b.steps, b.low, b.high, color=color, alpha=0.2, linewidth=0)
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


def _save(fig, ax, path: Path) -> Path:
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
