"""Turns the runs of one experiment into the paper's comparison: curves, figures, a table.

Input is plain data read from the pool (metric series and checkpoint evaluations per run), so
the analysis is testable without training anything. The definitions, stated once here and
repeated in every results file:

- *plateau*: the best level plain ddpg reaches, the peak of its seed-mean curve of the
  windowed step reward (the window, 4000 steps as in the paper, already smooths it). Its final
  level would be wrong: DDPG often collapses after its peak, and the question is how soon each
  method gets to what ddpg can do at all.
- *steps to reach*: the first step at which a method's seed-mean curve comes within
  ``reach_tolerance`` of that plateau, the tolerance being a share of the span of ddpg's curve
  (min to max) so the rule works for negative rewards too. Points before ``reach_min_step``
  do not count: there the window holds a few hundred steps of exploration luck.
- *holds*: the first step after which a method's curve never again falls below that level
  (to the end of training). Stricter than *reach*: a curve that touches the level early and
  sinks below it again (the corridor's ddpgfd did) reaches it early but holds it only later.
- *collision-free*: the first evaluation in which no mission of the set collided.
- *served*: the checkpoint the run would serve by the ranking rule
  (:mod:`app.storage.checkpoint_ranking`), and its *final evaluation*: more missions, on seeds
  of their own, with the laser noise of training.

Every per-seed figure also gets a median over seeds with a 95% bootstrap interval
(:mod:`app.experiment.intervals`), so two methods whose intervals overlap are reported as not
distinguishable.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from app.experiment.intervals import Interval, median_interval, ratio_interval

BASELINE = "ddpg"
"""The method whose plateau the others must reach (the paper's plain DDPG)."""
METHODS = (BASELINE, "ddpgfd", "td3", "td3fd")
"""What an experiment trains by default (the paper's two, then TD3 without and with the
demonstrations); ablation variants come after these."""
COLLAPSE_METRICS = (
    "q_demo",
    "q_pi_demo",
    "critic_loss_demo",
    "critic_loss_agent",
    "actor_saturation",
    "actor_demo_gap",
)
"""The learner's metrics that show what happens in a demonstration method's first steps."""


def method_order(runs: list[RunRecord]) -> list[str]:
    """The methods of ``runs``: the default ones first, then variants as they appear (no
    ddpg where it was not trained: ``--methods none`` compares variants alone)."""
    seen = list(dict.fromkeys(r.method for r in runs))
    return [m for m in METHODS if m in seen] + [m for m in seen if m not in METHODS]


@dataclass
class RunRecord:
    """One training run of the experiment, as the report needs it."""

    method: str
    """``ddpg``, ``ddpgfd`` or the name of an ablation variant."""
    seed: int
    run_id: int
    reward: list[tuple[int, float]]
    """(env step, mean step reward over the window)"""
    q: list[tuple[int, float]]
    evals: list[dict] = field(default_factory=list)
    """One dict per checkpoint evaluation: step, wall_s, missions, arrivals, collisions,
    timeouts, mean_time_to_goal_s, smoothness."""
    status: str = "finished"
    """The run's status in the pool; the results page names runs that did not finish."""
    commit: str | None = None
    """The code the run was created with (not recorded by runs made before 2026-12-13 13:10)."""
    demo_fraction: list[tuple[int, float]] = field(default_factory=list)
    """(env step, share of demonstrations in the batches sampled since the previous row)"""
    served: dict | None = None
    """The periodic evaluation (with its ``step``) of the checkpoint the run serves."""
    final: dict | None = None
    """That checkpoint's end-of-run evaluations (``selection``; ``noise_on`` / ``noise_off``,
    the final evaluation), once the run ended."""
    periodic_choice: dict | None = None
    """The checkpoint the periodic evaluation alone would serve (``step``, ``final_eval``),
    when a selection round chose another: runs finished before the round existed have a final
    evaluation of it, which measures what the round changed."""
    collapse: dict[str, list[tuple[int, float]]] = field(default_factory=dict)
    """The :data:`COLLAPSE_METRICS` series."""
    actor_reward: list[tuple[int, float]] | None = None
    """With a guide (``demo_pretrain_mode='guide'``): the same window over the actor's own
    missions; None where the actor drove every mission, so ``reward`` is its own."""

    @property
    def own_reward(self) -> list[tuple[int, float]]:
        """The windowed reward of the missions the run's actor drove itself."""
        return self.reward if self.actor_reward is None else self.actor_reward


def split_unevaluated(runs: list[RunRecord]) -> tuple[list[RunRecord], list[RunRecord]]:
    """``(measured, unevaluated)``: a run with no evaluation that did not end on its own (not
    started, still on its first stretch, or stopped before its first evaluation, as at a
    session's cutoff) was never measured, so it is left out of the figures instead of being
    counted as a seed that "never got there". A finished or failed run stays in as it is."""
    unmeasured = [not r.evals and r.status not in ("finished", "failed") for r in runs]
    return (
        [r for r, out in zip(runs, unmeasured, strict=True) if not out],
        [r for r, out in zip(runs, unmeasured, strict=True) if out],
    )


@dataclass(frozen=True)
class ReportConfig:
    reach_tolerance: float = 0.05
    reach_min_step: int = 1000
    grid_points: int = 200
    early_steps: int = 5000
    """The demonstrations' share of the sampled batches is reported up to this step too."""
    learner_steps: int = 10000
    """The critic's loss on own rows and the batches' mean Q are averaged up to this step: a
    seed that never learned to drive showed it there first (session 10: an n-step seed's
    loss was 1,600-4,200 against 94-205, its mean Q -57 against -11)."""


@dataclass
class Band:
    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray


def band(series: list[list[tuple[int, float]]], grid: np.ndarray) -> Band:
    """Seed mean and spread (min..max over seeds) of step series on a common grid; a seed
    contributes only where its series covers the grid point (no extrapolation)."""
    stacked = np.full((max(len(series), 1), len(grid)), np.nan)
    for i, points in enumerate(series):
        if not points:
            continue
        steps, values = np.asarray(points, dtype=float).T
        inside = (grid >= steps[0]) & (grid <= steps[-1])
        stacked[i, inside] = np.interp(grid[inside], steps, values)
    with warnings.catch_warnings():  # grid points no seed covers stay NaN, quietly
        warnings.simplefilter("ignore", RuntimeWarning)
        return Band(grid, np.nanmean(stacked, 0), np.nanmin(stacked, 0), np.nanmax(stacked, 0))


def first_step_reaching(curve: Band, threshold: float, min_step: int = 0) -> int | None:
    hit = np.flatnonzero(
        (curve.steps >= min_step) & (np.nan_to_num(curve.mean, nan=-np.inf) >= threshold)
    )
    return int(curve.steps[hit[0]]) if hit.size else None


def first_step_holding(curve: Band, threshold: float, min_step: int = 0) -> int | None:
    """The first grid step from which the seed-mean curve stays >= ``threshold`` to its end."""
    covered = (curve.steps >= min_step) & np.isfinite(curve.mean)
    steps, values = curve.steps[covered], curve.mean[covered]
    below = np.flatnonzero(values < threshold)
    if not steps.size or (below.size and below[-1] == steps.size - 1):
        return None
    return int(steps[below[-1] + 1]) if below.size else int(steps[0])


def first_collision_free(evals: list[dict]) -> dict | None:
    """The first evaluation without a collision (a robot that never moves passes this too,
    which is why the report puts the arrivals beside it)."""
    return _first(evals, lambda ev: ev["collisions"] == 0)


def first_all_arrived(evals: list[dict]) -> dict | None:
    """The first evaluation in which every mission reached the goal."""
    return _first(evals, lambda ev: ev["arrivals"] == ev["missions"])


def _first(evals: list[dict], ok) -> dict | None:
    for ev in sorted(evals, key=lambda e: e["step"]):
        if ev["missions"] > 0 and ok(ev):
            return ev
    return None


@dataclass
class OwnMissions:
    """The reach figures read again on the curve of the actor's own missions, for the
    methods whose self-play a guide partly drove: their ``reward`` curve holds the guide's
    drives, which can meet the ratio while the actor a user gets never drives (session 39)."""

    steps_to_reach: dict[str, int | None]
    ratios: dict[str, float | None]
    steps_to_hold: dict[str, int | None]
    hold_ratios: dict[str, float | None]
    reach: dict[str, list[float]]
    """Per method, per seed: steps to reach on its own curve (``inf`` for never)."""
    ratio_intervals: dict[str, Interval | None]
    bands: dict[str, Band]
    """Per method: the seed mean and spread of its actor's own curve (drawn dashed)."""


@dataclass
class Summary:
    methods: list[str]
    plateau: float | None
    threshold: float | None
    steps_to_reach: dict[str, int | None]
    ratios: dict[str, float | None]
    """Per method other than ddpg: its steps to reach divided by ddpg's."""
    steps_to_hold: dict[str, int | None]
    hold_ratios: dict[str, float | None]
    """Per method other than ddpg: its steps to hold the level divided by ddpg's to reach it."""
    collision_free: dict[str, list[dict | None]]
    """Per method, per seed: the first collision-free evaluation (or None)."""
    all_arrived: dict[str, list[dict | None]]
    """Per method, per seed: the first evaluation where every mission arrived (or None)."""
    final_eval: dict[str, list[dict | None]]
    bands: dict[str, dict[str, Band]]
    demo_share: dict[str, tuple[float | None, float | None]]
    """Per method: the mean share of demonstrations in its sampled batches up to
    ``early_steps`` and over the whole run (None without metric rows)."""
    seed_figures: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    """Per method, per figure (:data:`SEED_FIGURES`): one value per seed, ``inf`` for never."""
    intervals: dict[str, dict[str, Interval | None]] = field(default_factory=dict)
    """Per method, per figure: the median over seeds and its 95% bootstrap interval."""
    ratio_intervals: dict[str, Interval | None] = field(default_factory=dict)
    """Per method other than ddpg: median steps to reach over ddpg's, with its interval."""
    final_missions: int = 0
    """Missions of the served checkpoints' final evaluations (0 when none has one)."""
    curve_min: dict[str, tuple[float, int] | None] = field(default_factory=dict)
    """Per method: the lowest point of its seed-mean reward curve and its step (the early
    collapse of the demonstration methods shows here)."""
    own: OwnMissions | None = None
    """The guided methods' figures on their actors' own missions (None without one)."""


SEED_FIGURES = {
    "reach": "steps to reach ddpg's plateau (own curve)",
    "collision_free": "steps to the first collision-free evaluation",
    "curve_min": "lowest point of the seed's reward curve",
    "served_arrivals": "served checkpoint: arrivals in the periodic evaluation",
    "served_collisions": "served checkpoint: collisions in the periodic evaluation",
    "final_arrivals": "served checkpoint, final evaluation (laser noise on): arrivals",
    "final_collisions": "served checkpoint, final evaluation (laser noise on): collisions",
    "final_arrivals_off": "served checkpoint, final evaluation (laser noise off): arrivals",
    "final_collisions_off": "served checkpoint, final evaluation (laser noise off): collisions",
    "early_critic_loss_agent": f"critic's loss on own rows, mean over the first "
    f"{ReportConfig.learner_steps:,} steps",
    "early_q": f"mean Q of the sampled batches, mean over the first "
    f"{ReportConfig.learner_steps:,} steps",
}
"""What is measured per seed, and so gets a median and an interval."""


def _reach(curve: list[tuple[int, float]], grid, threshold: float | None, config) -> float:
    """A seed's steps to reach ddpg's plateau on ``curve`` (``inf`` for never; NaN without a
    plateau, when ddpg was not trained)."""
    if threshold is None:
        return math.nan
    hit = first_step_reaching(band([curve], grid), threshold, config.reach_min_step)
    return math.inf if hit is None else float(hit)


def _seed_figures(run: RunRecord, grid: np.ndarray, threshold: float | None, config) -> dict:
    """One run's per-seed figures (``inf`` where it never got there, NaN where not measured)."""
    nan = math.nan
    reach = _reach(run.reward, grid, threshold, config)
    free = first_collision_free(run.evals)
    rewards = [v for _, v in run.reward]
    served, final = run.served or {}, run.final or {}
    on, off = final.get("noise_on") or {}, final.get("noise_off") or {}
    return {
        "reach": reach,
        "collision_free": math.inf if free is None else float(free["step"]),
        "curve_min": float(min(rewards)) if rewards else nan,
        "served_arrivals": float(served.get("arrivals", nan)),
        "served_collisions": float(served.get("collisions", nan)),
        "final_arrivals": float(on.get("arrivals", nan)),
        "final_collisions": float(on.get("collisions", nan)),
        "final_arrivals_off": float(off.get("arrivals", nan)),
        "final_collisions_off": float(off.get("collisions", nan)),
        "early_critic_loss_agent": series_mean(
            run.collapse.get("critic_loss_agent", []), config.learner_steps
        ),
        "early_q": series_mean(run.q, config.learner_steps),
    }


def series_mean(series: list[tuple[int, float]], up_to: int | None) -> float:
    """The mean of a metric's rows up to step ``up_to`` (all with None; NaN without rows)."""
    values = [v for step, v in series if up_to is None or step <= up_to]
    return float(np.mean(values)) if values else math.nan


def summarize(runs: list[RunRecord], config: ReportConfig = ReportConfig()) -> Summary:
    last = max((p[0] for r in runs for p in r.reward), default=0)
    grid = np.linspace(0, last, config.grid_points) if last else np.zeros(1)
    methods = method_order(runs)
    bands = {
        m: {
            "reward": band([r.reward for r in runs if r.method == m], grid),
            "q": band([r.q for r in runs if r.method == m], grid),
        }
        for m in methods
    }
    plateau = threshold = None
    ddpg = bands[BASELINE]["reward"] if BASELINE in bands else None
    if ddpg is not None and np.isfinite(ddpg.mean).any():
        plateau = float(np.nanmax(ddpg.mean))
        span = plateau - float(np.nanmin(ddpg.mean))
        threshold = plateau - config.reach_tolerance * span

    def reached(find) -> dict[str, int | None]:
        return _first_steps(find, {m: bands[m]["reward"] for m in methods}, threshold, config)

    steps_to_reach, steps_to_hold = reached(first_step_reaching), reached(first_step_holding)
    base = steps_to_reach.get(BASELINE)
    by_method = {
        m: sorted((r for r in runs if r.method == m), key=lambda r: r.seed) for m in methods
    }
    return Summary(
        methods=methods,
        plateau=plateau,
        threshold=threshold,
        steps_to_reach=steps_to_reach,
        ratios=_per_baseline(steps_to_reach, base),
        steps_to_hold=steps_to_hold,
        hold_ratios=_per_baseline(steps_to_hold, base),
        collision_free={
            m: [first_collision_free(r.evals) for r in rs] for m, rs in by_method.items()
        },
        all_arrived={m: [first_all_arrived(r.evals) for r in rs] for m, rs in by_method.items()},
        final_eval={
            m: [max(r.evals, key=lambda e: e["step"]) if r.evals else None for r in rs]
            for m, rs in by_method.items()
        },
        bands=bands,
        **_spread(by_method, grid, threshold, config),
        demo_share={
            m: (
                mean_share(rs, config.early_steps),
                mean_share(rs, None),
            )
            for m, rs in by_method.items()
        },
        own=_own_missions(by_method, grid, threshold, config, base),
    )


def _first_steps(find, curves: dict[str, Band], threshold, config) -> dict[str, int | None]:
    """Per method: ``find`` (reaching or holding) on its curve, None without a plateau."""
    return {
        m: None if threshold is None else find(curve, threshold, config.reach_min_step)
        for m, curve in curves.items()
    }


def _per_baseline(steps: dict[str, int | None], base: int | None) -> dict[str, float | None]:
    """Each method's steps divided by ddpg's steps to reach (None where either is)."""
    return {
        m: steps[m] / base if base and steps[m] is not None else None
        for m in steps
        if m != BASELINE
    }


def _own_missions(by_method, grid, threshold, config, base) -> OwnMissions | None:
    """:class:`OwnMissions` for the guided methods (None where no run had a guide)."""
    guided = [m for m, rs in by_method.items() if any(r.actor_reward is not None for r in rs)]
    if not guided:
        return None
    curves = {m: band([r.own_reward for r in by_method[m]], grid) for m in guided}
    reach = _first_steps(first_step_reaching, curves, threshold, config)
    hold = _first_steps(first_step_holding, curves, threshold, config)
    per_seed = {
        m: [_reach(r.own_reward, grid, threshold, config) for r in by_method[m]] for m in guided
    }
    ddpg = _measured(
        [_reach(r.reward, grid, threshold, config) for r in by_method.get(BASELINE, [])]
    )
    return OwnMissions(
        steps_to_reach=reach,
        ratios=_per_baseline(reach, base),
        steps_to_hold=hold,
        hold_ratios=_per_baseline(hold, base),
        reach=per_seed,
        ratio_intervals={m: ratio_interval(_measured(v), ddpg) for m, v in per_seed.items()},
        bands=curves,
    )


def _measured(values: list[float]) -> list[float]:
    """The seeds' values without the NaNs of figures not measured (``inf``, never, stays)."""
    return [v for v in values if not math.isnan(v)]


def _spread(by_method: dict[str, list[RunRecord]], grid, threshold, config) -> dict:
    """Per-seed figures, their medians and intervals, the ratio's interval, curve minima."""
    figures = {}
    for m, rs in by_method.items():
        per_run = [_seed_figures(r, grid, threshold, config) for r in rs]
        figures[m] = {name: [f[name] for f in per_run] for name in SEED_FIGURES}
    intervals = {
        m: {name: median_interval(_measured(values)) for name, values in f.items()}
        for m, f in figures.items()
    }
    base = _measured(figures.get(BASELINE, {}).get("reach", []))
    ratios = {
        m: ratio_interval(_measured(f["reach"]), base) for m, f in figures.items() if m != BASELINE
    }
    curve_min = {}
    for m, rs in by_method.items():
        b = band([r.reward for r in rs], grid)
        i = int(np.nanargmin(b.mean)) if np.isfinite(b.mean).any() else None
        curve_min[m] = None if i is None else (float(b.mean[i]), int(b.steps[i]))
    finals = [(r.final or {}).get("missions", 0) for rs in by_method.values() for r in rs]
    return {
        "final_missions": max(finals, default=0),
        "seed_figures": figures,
        "intervals": intervals,
        "ratio_intervals": ratios,
        "curve_min": curve_min,
    }


def mean_share(runs: list[RunRecord], up_to: int | None) -> float | None:
    """The mean of the runs' demonstration-share rows (up to step ``up_to``)."""
    share = series_mean([p for r in runs for p in r.demo_fraction], up_to)
    return None if math.isnan(share) else share
