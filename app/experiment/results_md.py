"""Writes ``docs/results/<world>.md``: the command, commit and machine, the definitions, the
headline table against the targets, per-seed details, and the figures."""

from __future__ import annotations

import math
import statistics
from pathlib import Path

from app.experiment.intervals import fmt as fmt_interval
from app.experiment.report import (
    BASELINE,
    SEED_FIGURES,
    OwnMissions,
    ReportConfig,
    RunRecord,
    Summary,
)

TARGET_RATIO = 0.2
TARGET_STEPS = 25_000
TARGET_WALL_S = 15 * 60
TARGET_RATIO_HIGH = 0.3
"""The ratio interval's upper end must be at most this."""
SERVED_TARGETS = {
    # world: (min arrivals of 20 on the run's evaluation, final: min arrival share, max collision share)
    "cluttered": (19, 0.95, 0.02),
    "corridor": (17, None, None),
}
"""The served actor's targets per world, for every seed (issue 13)."""


def _fmt(value, digits: int = 1, unit: str = "") -> str:
    if value is None:
        return "not reached"
    if isinstance(value, float) and math.isnan(value):
        return "n/a"  # not measured (a run without those metric rows)
    return f"{value:,.{digits}f}{unit}" if isinstance(value, float) else f"{value:,}{unit}"


def _unfinished(runs: list[RunRecord]) -> list[str]:
    """A warning paragraph when some runs stopped short: their curves end early."""
    short = [r for r in runs if r.status != "finished"]
    if not short:
        return []
    names = ", ".join(f"{r.method} seed {r.seed} (run {r.run_id}, {_stopped_at(r)})" for r in short)
    return [f"**Not every run finished**: {names}. Their curves end where they stopped.", ""]


def _unevaluated(runs: list[RunRecord]) -> list[str]:
    """The runs left out of every figure because nothing of them was measured yet."""
    if not runs:
        return []
    names = ", ".join(
        f"{r.method} seed {r.seed}" + (f" ({_stopped_at(r)})" if r.reward else "") for r in runs
    )
    return [
        "**Not evaluated yet** (not started, or stopped before a first evaluation; left out of "
        f"every figure): {names}.",
        "",
    ]


def _stopped_at(run: RunRecord) -> str:
    return f"{run.status} at step {run.reward[-1][0] if run.reward else 0:,}"


def _commits(runs: list[RunRecord]) -> str:
    found = sorted({r.commit for r in runs if r.commit})
    missing = sum(1 for r in runs if not r.commit)
    text = ", ".join(f"commit {c}" for c in found)
    if missing:
        text += ("; " if text else "") + f"{missing} run(s) did not record their commit"
    return text or "no runs"


def _variants(variants: dict[str, str] | None) -> list[str]:
    if not variants:
        return []
    lines = ["Ablation variants, trained on the same seeds, budget and demonstrations:", ""]
    lines += [f"- `{name}`: {what}" for name, what in variants.items()]
    return [*lines, ""]


def _served(run: RunRecord) -> str:
    if not run.served:
        return "n/a"
    s = run.served
    if "missions" not in s:
        return f"{s['step']:,} (not evaluated)"
    return f"{s['step']:,}: {s['arrivals']} / {s['collisions']} / {s['timeouts']}"


def _counts(result: dict | None) -> str:
    return (
        "n/a"
        if not result
        else f"{result['arrivals']}/{result['missions']}, {result['collisions']}"
    )


def _final(run: RunRecord) -> str:
    final = run.final or {}
    if not final.get("noise_on"):
        return "n/a"
    return f"{_counts(final['noise_on'])} / {_counts(final.get('noise_off'))}"


def _selection_rounds(runs: list[RunRecord]) -> list[str]:
    """Per run: what the periodic evaluation alone would serve, against what the end-of-run
    selection round chose (app/learner/run_end.py), both with their final evaluations."""
    rounds = [r for r in runs if (r.final or {}).get("selection")]
    if not rounds:
        return []
    lines = [
        "",
        "## Selection round",
        "",
        "Each run's best checkpoints by the periodic evaluation drove a selection round (laser "
        "noise on, seeds of its own); the best on it is served. Where it chose another checkpoint "
        "than the periodic evaluation alone, both columns show the final evaluation (laser noise "
        "on, arrivals/missions, collisions) where that checkpoint has one.",
        "",
        "| method | seed | periodic choice: step, final evaluation | served: step, selection "
        "round, final evaluation |",
        "|---|---|---|---|",
    ]
    for r in sorted(rounds, key=lambda r: (r.method, r.seed)):
        served = f"{r.served['step']:,}, {_counts(r.final['selection'])}, "
        served += _counts(r.final.get("noise_on"))
        if r.periodic_choice is None:
            periodic = "the same"
        else:
            choice = r.periodic_choice
            periodic = (
                f"{choice['step']:,}, {_counts((choice['final_eval'] or {}).get('noise_on'))}"
            )
        lines.append(f"| {r.method} | {r.seed} | {periodic} | {served} |")
    return lines


def _across_seeds(
    world: str, summary: Summary, methods: list[str], planned_seeds: int | None
) -> list[str]:
    """Medians over seeds with 95% bootstrap intervals, whether each method can be told
    apart from ddpg (where ddpg was trained), and the served actor's targets seed by seed."""
    iv = summary.intervals
    base_iv = iv.get(BASELINE, {})
    lines = [
        "",
        "## Across seeds: median and 95% bootstrap interval",
        "",
        "Each cell is the median over seeds, with the 95% percentile interval of that median "
        "over 10,000 seed resamples in brackets (`never`: a seed that did not get there counts "
        "as never)."
        + (
            " *Not distinguishable* means the method's interval overlaps ddpg's."
            if BASELINE in methods
            else ""
        ),
        "",
        "| figure | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for key, label in SEED_FIGURES.items():
        if all(iv[m].get(key) is None for m in methods):
            continue
        digits = 2 if key == "curve_min" else 0
        cells = []
        for m in methods:
            cell = fmt_interval(iv[m].get(key), digits)
            mine, base = iv[m].get(key), base_iv.get(key)
            if m != BASELINE and mine and base and mine.overlaps(base):
                cell += ", not distinguishable"
            cells.append(cell)
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if BASELINE in methods:
        ratio_cells = [
            "1" if m == BASELINE else fmt_interval(summary.ratio_intervals.get(m), 2)
            for m in methods
        ]
        lines.append(
            f"| median steps to reach over ddpg's (target <= {TARGET_RATIO}, upper end <= "
            f"{TARGET_RATIO_HIGH}) | " + " | ".join(ratio_cells) + " |"
        )
    if BASELINE in methods and summary.own is not None:
        own = summary.own.ratio_intervals
        cells = [fmt_interval(own[m], 2) if m in own else "-" for m in methods]
        lines.append(
            "| the same, on the curve of the actor's own missions (guided methods) | "
            + " | ".join(cells)
            + " |"
        )
    minima = [
        "n/a" if summary.curve_min.get(m) is None
        else f"{summary.curve_min[m][0]:.2f} at step {summary.curve_min[m][1]:,}"
        for m in methods
    ]  # fmt: skip
    lines.append("| lowest point of the seed-mean reward curve | " + " | ".join(minima) + " |")
    lines += ["", *_served_targets(world, summary, methods, planned_seeds)]
    return lines


def _own_rows(row, own: OwnMissions, methods: list[str]) -> None:
    """The headline's reach rows again for the guided methods, on their actors' own missions:
    the ratio counts there, since the guide's drives are not the actor a user gets."""
    guided = own.steps_to_reach

    def cells(values: dict, digits: int) -> list[str]:
        return [_fmt(values[m], digits) if m in guided else "-" for m in methods]

    def meets(ratios: dict) -> str:
        return ", ".join(
            f"{m}: {'yes' if r is not None and r <= TARGET_RATIO else 'no'}"
            for m, r in ratios.items()
        )

    row(
        "steps to reach it on the curve of the actor's own missions (its steps in the same "
        "4000-step windows; a guide drove the rest)",
        cells(own.steps_to_reach, 1),
    )
    row(
        "ratio of the actor's own steps to reach to ddpg's",
        cells(own.ratios, 2),
        f"<= {TARGET_RATIO}",
        meets(own.ratios),
    )
    row("steps after which the actor's own curve holds ddpg's plateau", cells(own.steps_to_hold, 1))
    row(
        "ratio of the actor's own steps to hold to ddpg's steps to reach",
        cells(own.hold_ratios, 2),
        f"(stricter; <= {TARGET_RATIO})",
        meets(own.hold_ratios),
    )


def _served_targets(
    world: str, summary: Summary, methods: list[str], planned_seeds: int | None
) -> list[str]:
    """Issue 13's per-seed targets for the served actor, method by method. The target is
    every one of ``planned_seeds``, so a method with seeds not yet run has not met it."""
    if world not in SERVED_TARGETS:
        return []
    need, share_in, share_out = SERVED_TARGETS[world]
    rule = f"0 collisions and at least {need} arrivals on the run's evaluation"
    if share_in is not None:
        rule += (
            f", and at least {share_in:.0%} arrivals with at most {share_out:.0%} collisions on "
            "its final evaluation (laser noise on)"
        )
    lines = [
        f"Served actor, every seed: {rule}.",
        "",
        "| method | seeds meeting it | met |",
        "|---|---|---|",
    ]
    for m in methods:
        f = summary.seed_figures[m]
        ok = []
        for i in range(len(f["served_arrivals"])):
            good = f["served_collisions"][i] == 0 and f["served_arrivals"][i] >= need
            if share_in is not None:
                n = summary.final_missions or 1
                good = good and f["final_arrivals"][i] >= share_in * n
                good = good and f["final_collisions"][i] <= share_out * n
            ok.append(good)
        missing = max(0, (planned_seeds or 0) - len(ok))
        count = f"{sum(ok)} of {len(ok)}" + (f" ({missing} not run)" if missing else "")
        lines.append(f"| {m} | {count} | {'yes' if ok and all(ok) and not missing else 'no'} |")
    return lines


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
    variants: dict[str, str] | None = None,
    unevaluated: list[RunRecord] | None = None,
    planned_seeds: int | None = None,
    demo_text: str = "scripted steps recorded through the game websocket (the stand-in for "
    "the paper's human players; labelled `scripted`)",
    baseline_text: str | None = None,
    title: str | None = None,
) -> str:
    """``variants`` maps an ablation's name to what it changes (shown under the definitions);
    ``baseline_text`` says where the methods without demonstrations come from when they were
    not trained in this experiment's pool (``--baseline-from``); ``title`` is the page's name
    where it is more than the world's (a crowd page adds its mix and dose); ``planned_seeds``
    is the experiment's seeds per method; ``unevaluated`` are the runs left out of the figures
    (:func:`app.experiment.report.split_unevaluated`), named on the page."""
    methods = summary.methods
    seeds = sorted({r.seed for r in runs})
    missions = max((e["missions"] for r in runs for e in r.evals), default=0)
    lines = [
        f"# Results: {title or world}",
        "",
        f"Mode: **{mode}**. Command: `{command}`  ",
        f"Machine: {machine}  ",
        f"Runs trained at: {_commits(runs)}  ",
        f"Measured: {measured}. Seeds: {len(seeds)} ({', '.join(map(str, seeds))}). "
        f"Demonstrations: {demos} {demo_text}."
        + (
            f"  \nMethods without demonstrations (ddpg, td3): not trained here; {baseline_text}."
            if baseline_text
            else ""
        ),
        "",
        "Definitions: *plateau* is the best level plain ddpg reaches (the peak of its seed-mean "
        "4000-step windowed step reward; DDPG often falls back after it, so its final level is not "
        f"what it can reach); a method *reaches* it at the first step (from step {report.reach_min_step:,} "
        f"on) its seed-mean curve is within {report.reach_tolerance:.0%} "
        "of the span of ddpg's curve below the plateau, and *holds* it from the first step "
        "after which the curve never falls below that level again; *collision-free* is the first evaluation "
        f"({missions} seeded missions, laser noise off, deterministic actor) with no collision "
        "(a robot that stands still passes it too, so the arrivals stand beside it); *learner "
        "wall-clock* is the seconds the run's learner process had been running when that "
        "evaluation began (self-play, updates, earlier evaluations and buffer rebuilds after a "
        "restart; time when it was stopped excluded), with the runs sharing the machine as listed above.",
        "",
        *_unfinished(runs),
        *_unevaluated(unevaluated or []),
        *_variants(variants),
        "## Headline",
        "",
        "| figure | " + " | ".join(methods) + " | target | met |",
        "|---|" + "---|" * len(methods) + "---|---|",
    ]

    def row(label: str, cells: list[str], target: str = "", met: str = "") -> None:
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {target} | {met} |")

    def verdict(ok: dict[str, bool]) -> str:
        """Which of the methods other than ddpg meet a target."""
        return ", ".join(f"{m}: {'yes' if good else 'no'}" for m, good in ok.items())

    def at_most(values: dict, limit: float) -> dict[str, bool]:
        return {m: values[m] is not None and values[m] <= limit for m in others}

    others = [m for m in methods if m != BASELINE]
    if BASELINE in methods:  # the plateau is ddpg's: without its runs there is none
        reach, ratios = summary.steps_to_reach, summary.ratios
        row(
            f"steps to reach ddpg's plateau ({_fmt(summary.threshold, 2)} per step)",
            [_fmt(reach[m]) for m in methods],
        )
        row(
            "ratio of steps to ddpg's",
            ["1" if m == BASELINE else _fmt(ratios[m], 2) for m in methods],
            f"<= {TARGET_RATIO}",
            verdict(at_most(ratios, TARGET_RATIO)),
        )
        row(
            "steps after which it holds ddpg's plateau to the end",
            [_fmt(summary.steps_to_hold[m]) for m in methods],
        )
        row(
            "ratio of those steps to ddpg's steps to reach",
            ["-" if m == BASELINE else _fmt(summary.hold_ratios[m], 2) for m in methods],
            f"(stricter; <= {TARGET_RATIO})",
            verdict(at_most(summary.hold_ratios, TARGET_RATIO)),
        )
        if summary.own is not None:
            _own_rows(row, summary.own, methods)
    free = summary.collision_free

    def median_of(found_by_seed: dict[str, list], method: str, key: str):
        """Median over seeds, or None unless every seed got there."""
        found = [e[key] for e in found_by_seed[method] if e is not None]
        if len(found) < len(found_by_seed[method]) or not found:
            return None
        return statistics.median(found)

    free_steps = {m: median_of(free, m, "step") for m in methods}
    free_wall = {m: median_of(free, m, "wall_s") for m in methods}
    row(
        f"first evaluation with no collision in its {missions} missions, median step over seeds",
        [_fmt(free_steps[m], 0) for m in methods],
        f"<= {TARGET_STEPS:,} steps",
        verdict(at_most(free_steps, TARGET_STEPS)),
    )
    row(
        "learner wall-clock to that evaluation, median",
        [_fmt(free_wall[m], 0, " s") for m in methods],
        f"<= {TARGET_WALL_S} s",
        verdict(
            {
                m: steps_ok and free_wall[m] <= TARGET_WALL_S
                for m, steps_ok in at_most(free_steps, TARGET_STEPS).items()
            }
        ),
    )
    arrived = summary.all_arrived
    row(
        f"first evaluation where all {missions} missions arrived, median step",
        [_fmt(median_of(arrived, m, "step")) for m in methods],
    )
    for key, label in (
        ("smoothness", "smoothness at the last evaluation, mean abs dw (rad/s per step)"),
        ("arrivals", "arrivals at the last evaluation, mean over seeds"),
        ("collisions", "collisions at the last evaluation, mean over seeds"),
    ):
        vals = {
            m: [e[key] for e in summary.final_eval[m] if e is not None and e.get(key) is not None]
            for m in methods
        }
        row(label, [_fmt(statistics.mean(v), 3) if v else "n/a" for v in vals.values()])
    last_wall = {m: [e["wall_s"] for e in summary.final_eval[m] if e is not None] for m in methods}
    row(
        "learner wall-clock to the last evaluation, mean over seeds (median; what the update's "
        "speed changes)",
        [
            f"{_fmt(statistics.mean(v), 0, ' s')} ({_fmt(statistics.median(v), 0, ' s')})"
            if v
            else "n/a"
            for v in last_wall.values()
        ],
    )
    row(
        f"share of demonstrations in the sampled batches, mean up to step "
        f"{report.early_steps:,} / over the run",
        [
            " / ".join("n/a" if x is None else f"{x:.2f}" for x in summary.demo_share[m])
            for m in methods
        ],
    )
    lines += _across_seeds(world, summary, methods, planned_seeds)
    lines += [
        "",
        "## Per seed",
        "",
        "| method | seed | run | first collision-free step | learner wall-clock | "
        "last eval: arrivals / collisions / timeouts | served checkpoint: step, its evaluation "
        "| its final evaluation, noise on / off: arrivals, collisions "
        f"| first {report.learner_steps:,} steps: critic's loss on own rows, mean Q |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        for run, first, last, early_loss, early_q in zip(
            sorted((r for r in runs if r.method == m), key=lambda r: r.seed),
            free[m],
            summary.final_eval[m],
            summary.seed_figures[m]["early_critic_loss_agent"],
            summary.seed_figures[m]["early_q"],
            strict=True,
        ):
            tail = "n/a"
            if last is not None:
                tail = f"{last['arrivals']} / {last['collisions']} / {last['timeouts']}"
                if last.get("collided_missions"):  # recorded by learners since 2026-12-13
                    tail += (
                        f" (collided: missions {', '.join(map(str, last['collided_missions']))})"
                    )
            lines.append(
                f"| {m} | {run.seed} | {run.run_id} | {_fmt(first and first['step'])} | "
                f"{_fmt(first and first['wall_s'], 0, ' s')} | {tail} | {_served(run)} "
                f"| {_final(run)} | {_fmt(early_loss, 0)}, {_fmt(early_q, 1)} |"
            )
    lines += _selection_rounds(runs)
    lines += ["", "## Figures", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    return "\n".join(lines) + "\n"
