"""``navcoach experiment --world cluttered|corridor --seeds K --steps N [--quick|--full]``.

From an empty pool of its own (``--data-dir``), it records demonstrations through the game
websocket (the scripted demonstrator; with ``--demos crowd:MIX`` ``navcoach crowd`` keyboard
players, and the page, figures and data directory are named after the mix), trains ``ddpg``,
``ddpgfd``, ``td3`` and ``td3fd`` (``--methods`` for fewer) on the same seeds and budget, and
writes ``docs/results/<world>.md`` with the figures. Stop it with Ctrl-C; the same command resumes.
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
import sys
from pathlib import Path

MODES = {
    # (seeds, steps, eval_every): quick is about 7 minutes a run with two learners on 2
    # cores; 5 seeds, because at 3 the same command twice moved the steps ratio from 0.36 to
    # 0.59 (docs/results/history/README.md, section 3b).
    "quick": (5, 25_000, 2_500),
    "full": (5, 80_000, 5_000),
}


def configure(parser: argparse.ArgumentParser) -> None:
    from app.experiment.report import METHODS  # numpy only

    parser.add_argument("--world", required=True, help="world to run in (cluttered or corridor)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", dest="mode", action="store_const", const="quick")
    mode.add_argument("--full", dest="mode", action="store_const", const="full")
    parser.set_defaults(mode="quick")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per method (mode default)")
    parser.add_argument("--steps", type=int, default=None, help="env steps per run (mode default)")
    parser.add_argument("--eval-every", type=int, default=None, help="steps between evaluations")
    parser.add_argument(
        "--demos", default="1000",
        help="N scripted demonstration steps, or crowd[:MIX] to record them with navcoach crowd "
        "keyboard players (MIX as navcoach crowd --mix; its default mix without one)",
    )  # fmt: skip
    parser.add_argument(
        "--demo-steps", type=int, default=None,
        help="with --demos crowd[:MIX]: crowd demonstration steps to record (default 1000)",
    )  # fmt: skip
    parser.add_argument(
        "--exclude-persona", dest="excluded_personas", action="append", default=[],
        metavar="PERSONA",
        help="with --demos crowd:MIX: once recorded, exclude every player of this persona "
        "from training by moderation, as an operator would (repeatable; a pool of its own)",
    )  # fmt: skip
    parser.add_argument(
        "--crowd-players", type=int, default=None,
        help="with --demos crowd[:MIX]: players recording at once (default 10; fewer for a "
        "small dose, so that their missions end before the recording does)",
    )  # fmt: skip
    parser.add_argument("--jobs", type=int, default=None, help="learners at once (default: cores)")
    parser.add_argument(
        "--data-dir", type=Path, default=None, help="default: data/experiment-<world>"
    )
    parser.add_argument("--out", type=Path, default=Path("docs/results"), help="results folder")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="learner config override for every run (for ablations; changes the experiment tag)",
    )  # fmt: skip
    parser.add_argument(
        "--methods", default=",".join(METHODS),
        help=f"which of {', '.join(METHODS)} to train (ddpg always; default all), or 'none' "
        "(only the --variant ones: the page has no ddpg plateau)",
    )  # fmt: skip
    parser.add_argument(
        "--variant", dest="variants", action="append", default=[], metavar="NAME=PRESET[,K=V...]",
        help="an ablation trained beside ddpg and ddpgfd on the same seeds, e.g. "
        "fd-pretrain=ddpgfd,demo_pretrain_updates=2000 (repeatable)",
    )  # fmt: skip
    parser.add_argument(
        "--baseline-from", type=Path, default=None, metavar="DATA_DIR",
        help="report the ddpg (and td3) runs of the experiment in DATA_DIR instead of "
        "training them again: they learn the same whatever demonstrations a pool holds",
    )  # fmt: skip
    parser.add_argument(
        "--train-seeds", default=None, metavar="LIST",
        help="train only these of the --seeds (0-based, e.g. 2,3) this time; the page reports "
        "every run that has trained and names the others as not run",
    )  # fmt: skip
    parser.add_argument(
        "--report-only", action="store_true", help="rewrite the results from what is in the pool"
    )


def run(args: argparse.Namespace) -> int:
    from app.bench import machine_summary
    from app.client.personas import parse_mix
    from app.experiment import recording, runner
    from app.experiment.figures import write_figures
    from app.experiment.report import ReportConfig, split_unevaluated, summarize
    from app.experiment.results_md import render
    from app.game.worlds import list_worlds
    from app.storage.pool import Pool

    if args.world not in list_worlds():
        raise ValueError(f"--world must be one of {list_worlds()}, got {args.world!r}")
    seeds, steps, eval_every = MODES[args.mode]
    demos = runner.parse_demos(args.demos)
    crowd_mix = demos if isinstance(demos, str) else None
    if crowd_mix is None and args.demo_steps is not None:
        raise ValueError("--demo-steps goes with --demos crowd[:MIX]; --demos N says how many")
    if crowd_mix is None and args.crowd_players is not None:
        raise ValueError("--crowd-players goes with --demos crowd[:MIX]")
    excluded = tuple(dict.fromkeys(args.excluded_personas))
    if excluded and crowd_mix is None:
        raise ValueError("--exclude-persona goes with --demos crowd:MIX")
    absent = [p for p in excluded if p not in parse_mix(crowd_mix)] if excluded else []
    if absent:
        raise ValueError(f"--exclude-persona {absent[0]!r}: no such persona in the mix")
    demo_steps = runner.ExperimentConfig.demo_transitions
    demo_steps = demo_steps if args.demo_steps is None else args.demo_steps
    slug = runner.ExperimentConfig(
        args.world,
        1,
        1,
        Path("."),
        demo_transitions=demo_steps,
        crowd_mix=crowd_mix,
        excluded_personas=excluded,
    ).name
    defaults = runner.ExperimentConfig(world=args.world, seeds=1, steps=1, data_dir=Path("."))
    config = runner.ExperimentConfig(
        world=args.world,
        seeds=args.seeds or seeds,
        steps=args.steps or steps,
        eval_every=args.eval_every or eval_every,
        demo_transitions=demo_steps if crowd_mix else demos,
        crowd_mix=crowd_mix,
        excluded_personas=excluded,
        crowd_players=defaults.crowd_players if args.crowd_players is None else args.crowd_players,
        jobs=args.jobs or defaults.jobs,
        data_dir=(args.data_dir or Path("data") / f"experiment-{slug}").resolve(),
        learner_overrides=tuple(args.overrides),
        variants=tuple(runner.parse_variant(v) for v in args.variants),
        base_methods=runner.parse_methods(args.methods),
        baseline_from=args.baseline_from.resolve() if args.baseline_from else None,
        train_seeds=None
        if args.train_seeds is None
        else _parse_train_seeds(args.train_seeds, args.seeds or seeds),
    )
    if not config.methods:
        raise ValueError("--methods none trains only the variants: give at least one --variant")
    if len({m.name for m in config.methods}) != len(config.methods):
        raise ValueError("--variant names must differ from each other")
    for name in ("seeds", "steps", "eval_every", "demo_transitions", "crowd_players", "jobs"):
        if getattr(config, name) < 1:
            raise ValueError(f"{name} must be at least 1, got {getattr(config, name)}")
    baseline_db = config.baseline_from / "navcoach.db" if config.baseline_from else None
    if baseline_db is not None and (
        baseline_db.parent == config.data_dir or not baseline_db.is_file()
    ):
        raise ValueError(
            f"--baseline-from {config.baseline_from}: no other experiment's pool there "
            "(it must be another experiment's --data-dir)"
        )
    config.data_dir.mkdir(parents=True, exist_ok=True)
    pool = Pool.from_url(config.database_url)
    baseline = Pool.from_url(f"sqlite:///{baseline_db}") if baseline_db else None
    try:
        pool.upgrade()
        demos = pool.counts_by_source(config.world).get(config.demo_source, 0)
        jobs = runner.find_or_create_runs(config, pool, baseline)
        if not args.report_only:
            # recording runs in real time: none when nothing trained here learns from it
            if any(job.method.uses_demos for job in jobs):
                demos = recording.record_demonstrations(config, pool)
                recording.exclude_personas(config, pool)
            else:
                runner.log("no method here learns from demonstrations: nothing to record")
            runner.train_all(config, pool, jobs)
        records = runner.collect(pool, jobs, baseline)
    finally:
        pool.close()
        if baseline is not None:
            baseline.close()
    records, unevaluated = split_unevaluated(records)
    report = ReportConfig()
    summary = summarize(records, report)
    machine = machine_summary()  # before the figures change tracked files (a "-dirty" commit)
    figures = write_figures(config.name, summary, records, args.out)
    text = render(
        world=config.world,
        title=config.name,
        mode=args.mode
        if (config.seeds, config.steps, config.eval_every) == MODES[args.mode]
        and not args.overrides
        else f"{args.mode} (custom)",
        # the command that produces these figures (a --report-only rewrite shows the same)
        command="navcoach " + shlex.join(_page_command(sys.argv[1:])),
        machine=f"{machine} (this page's); this experiment's learners: {config.jobs} at once",
        measured=dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        demos=demos,
        summary=summary,
        runs=records,
        unevaluated=unevaluated,
        planned_seeds=config.seeds,
        figures=figures,
        report=report,
        variants={m.name: m.describe() for m in config.variants},
        demo_text=config.demo_text(),
        baseline_text=_baseline_text(config),
    )
    out = args.out / f"{config.name}.md"
    out.write_text(text)
    print(text)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _baseline_text(config) -> str | None:
    """Where the page's methods without demonstrations come from, if not from this pool."""
    if config.baseline_from:
        return f"the runs of `{config.baseline_from}`, its pool's run ids"
    if not config.base_methods:
        return (
            "`--methods none` trained only the variants, so the page has no ddpg column and no "
            "figure that needs its plateau (the steps to reach it, the ratios)"
        )
    return None


def _parse_train_seeds(text: str, seeds: int) -> tuple[int, ...]:
    try:
        chosen = tuple(dict.fromkeys(int(x) for x in text.split(",")))
    except ValueError:
        raise ValueError(f"--train-seeds takes seeds separated by commas, got {text!r}") from None
    outside = [s for s in chosen if not 0 <= s < seeds]
    if outside:
        raise ValueError(f"--train-seeds {outside[0]}: the seeds are 0 to {seeds - 1}")
    return chosen


def _page_command(argv: list[str]) -> list[str]:
    """The command that rewrites the whole page: without ``--report-only`` and without
    ``--train-seeds`` (which only said what one start trained)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--train-seeds":
            skip = True
        elif a != "--report-only" and not a.startswith("--train-seeds="):
            out.append(a)
    return out
