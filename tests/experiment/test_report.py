"""The experiment's analysis on constructed curves, where the right answer is known."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.experiment.figures import write_figures
from app.experiment.report import (
    ReportConfig,
    RunRecord,
    band,
    first_collision_free,
    split_unevaluated,
    summarize,
)
from app.experiment.results_md import render


def ramp(reach_at: int, level: float, last: int = 20_000, start: float = -5.0):
    """A reward curve rising linearly from ``start`` to ``level`` at ``reach_at``, then flat."""
    steps = np.arange(0, last + 1, 500)
    values = np.where(steps >= reach_at, level, start + (level - start) * steps / reach_at)
    return [(int(s), float(v)) for s, v in zip(steps, values, strict=True)]


def evals(collision_free_from: int, last: int = 20_000):
    return [
        {
            "step": s,
            "wall_s": s / 50.0,
            "missions": 20,
            "arrivals": 20 if s >= collision_free_from else 10,
            "collisions": 0 if s >= collision_free_from else 5,
            "timeouts": 0 if s >= collision_free_from else 5,
            "smoothness": 0.1,
        }
        for s in range(2500, last + 1, 2500)
    ]


def runs():
    out = []
    for seed in range(3):
        out.append(
            RunRecord("ddpg", seed, seed, ramp(15_000, 5.0), ramp(15_000, 20.0), evals(20_000))
        )
        out.append(
            RunRecord("ddpgfd", seed, 10 + seed, ramp(3_000, 6.0), ramp(3_000, 25.0), evals(5_000))
        )
    return out


def test_band_mean_and_spread_do_not_extrapolate():
    grid = np.array([0.0, 5.0, 10.0, 20.0])
    b = band([[(0, 0.0), (10, 10.0)], [(0, 2.0), (20, 22.0)]], grid)
    assert b.mean[:3] == pytest.approx([1.0, 6.0, 11.0])
    assert b.mean[3] == pytest.approx(22.0)  # only the second seed covers step 20
    assert b.low[1] == pytest.approx(5.0) and b.high[1] == pytest.approx(7.0)


def test_plateau_reach_and_ratio():
    s = summarize(runs())
    assert s.plateau == pytest.approx(5.0)
    # within 5% of the span (10) below the plateau: 4.5, reached by ddpg at ~14,300 steps
    assert s.threshold == pytest.approx(4.5)
    assert 13_500 <= s.steps_to_reach["ddpg"] <= 15_000
    assert s.steps_to_reach["ddpgfd"] <= 3_000
    assert s.ratios["ddpgfd"] == pytest.approx(
        s.steps_to_reach["ddpgfd"] / s.steps_to_reach["ddpg"]
    )


def test_collision_free_is_the_first_clean_evaluation():
    assert first_collision_free(evals(7_500))["step"] == 7_500
    assert first_collision_free(evals(99_999)) is None


def test_never_reaching_gives_none():
    data = [
        RunRecord("ddpg", 0, 1, ramp(10_000, 5.0), [], []),
        RunRecord("ddpgfd", 0, 2, ramp(10_000, 1.0), [], []),
    ]
    s = summarize(data)
    assert s.steps_to_reach["ddpgfd"] is None and s.ratios["ddpgfd"] is None


def test_results_page_and_figures(tmp_path):
    data = runs()
    slow = data[4]  # ddpg seed 2: its learner took four times as long, so mean != median
    assert (slow.method, slow.seed) == ("ddpg", 2)
    data[4] = dataclasses.replace(
        slow, evals=[{**e, "wall_s": 4 * e["wall_s"]} for e in slow.evals]
    )
    s = summarize(data)
    figures = write_figures("cluttered", s, data, tmp_path)
    assert all(p.exists() and p.stat().st_size > 5_000 for p in figures)
    from app.experiment.report import ReportConfig

    text = render(
        world="cluttered", mode="quick", command="navcoach experiment --world cluttered",
        machine="test", measured="now", demos=1000, summary=s, runs=data, figures=figures,
        report=ReportConfig(),
    )  # fmt: skip
    assert "| steps to reach ddpg's plateau" in text and "| ddpgfd: yes |" in text
    assert "cluttered_reward.png" in text
    assert "| share of demonstrations in the sampled batches, mean up to step 5,000" in text
    assert "| n/a / n/a | n/a / n/a |" in text  # these records carry no share rows
    assert "| learner wall-clock to the last evaluation, mean over seeds (median" in text
    # the last evaluation, step 20,000, at wall_s 400 (ddpg: 400, 400 and 1,600)
    assert "| 800 s (400 s) | 400 s (400 s) |" in text


def test_an_early_spike_is_not_reaching_the_plateau():
    spike = [(0, 9.0), (500, 9.0), (1000, -5.0)] + ramp(12_000, 5.0)[3:]
    data = [
        RunRecord("ddpg", 0, 1, ramp(12_000, 5.0), [], []),
        RunRecord("ddpgfd", 0, 2, spike, [], []),
    ]
    s = summarize(data)
    assert s.steps_to_reach["ddpgfd"] > 10_000


def test_all_arrived_needs_every_mission():
    ev = evals(5_000)
    ev[1]["arrivals"] = 19  # step 5000: collision-free but one timeout
    s = summarize([RunRecord("ddpg", 0, 1, ramp(1000, 1.0), [], ev)])
    assert s.collision_free["ddpg"][0]["step"] == 5_000
    assert s.all_arrived["ddpg"][0]["step"] == 7_500


def test_plateau_is_ddpgs_peak_even_when_it_collapses_later():
    collapse = ramp(10_000, 8.0)[:25] + [(s, -8.0) for s in range(12_500, 20_001, 500)]
    data = [
        RunRecord("ddpg", 0, 1, collapse, [], []),
        RunRecord("ddpgfd", 0, 2, ramp(2_000, 8.0), [], []),
    ]
    s = summarize(data)
    assert s.plateau == pytest.approx(8.0)
    assert s.steps_to_reach["ddpg"] < 10_500
    assert s.ratios["ddpgfd"] < 0.25


def test_results_page_names_unfinished_runs(tmp_path):
    from app.experiment.report import ReportConfig

    data = runs()
    data[-1].status = "stopped"
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=summarize(data), runs=data, figures=[], report=ReportConfig(),
    )  # fmt: skip
    assert "**Not every run finished**: ddpgfd seed 2 (run 12, stopped at step 20,000)" in text
    assert "Runs trained at: 6 run(s) did not record their commit" in text
    for run in data[:5]:
        run.commit = "abc1234"
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=summarize(data), runs=data, figures=[], report=ReportConfig(),
    )  # fmt: skip
    assert "Runs trained at: commit abc1234; 1 run(s) did not record their commit" in text


def test_a_variant_gets_its_own_column_ratio_and_curve(tmp_path):
    from app.experiment.report import ReportConfig

    data = runs() + [
        RunRecord("fd-pretrain", seed, 20 + seed, ramp(1_500, 7.0), ramp(1_500, 30.0), evals(2_500))
        for seed in range(3)
    ]
    s = summarize(data)
    assert s.methods == ["ddpg", "ddpgfd", "fd-pretrain"]
    assert s.ratios["fd-pretrain"] < s.ratios["ddpgfd"] < 0.2
    figures = write_figures("cluttered", s, data, tmp_path)
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=s, runs=data, figures=figures, report=ReportConfig(),
        variants={"fd-pretrain": "preset `ddpgfd` with `demo_pretrain_updates=2000`"},
    )  # fmt: skip
    assert "| figure | ddpg | ddpgfd | fd-pretrain | target | met |" in text
    assert "ddpgfd: yes, fd-pretrain: yes" in text
    assert "- `fd-pretrain`: preset `ddpgfd` with `demo_pretrain_updates=2000`" in text
    assert "| fd-pretrain | 2 | 22 | 2,500 |" in text


def test_a_guided_method_is_also_read_on_its_actors_own_missions(tmp_path):
    """A guide's drives lift the training curve early; the ratio is read again on the curve
    of the actor's own missions, which here reaches ddpg's plateau only after 7,500 steps."""
    guided = [
        RunRecord(
            "guidehalf", seed, 30 + seed, ramp(1_500, 7.0), ramp(1_500, 30.0), evals(5_000),
            actor_reward=ramp(9_000, 6.0)[2:],  # none before the actor's first own window
        )
        for seed in range(3)
    ]  # fmt: skip
    data = runs() + guided
    s = summarize(data)
    assert s.ratios["guidehalf"] < 0.2  # the curve with the guide's drives
    own = s.own
    assert set(own.steps_to_reach) == {"guidehalf"} and "ddpgfd" not in own.ratios
    assert 7_500 <= own.steps_to_reach["guidehalf"] <= 9_000  # 4.5 at 7,773
    assert own.ratios["guidehalf"] == pytest.approx(
        own.steps_to_reach["guidehalf"] / s.steps_to_reach["ddpg"]
    )
    assert own.ratios["guidehalf"] > 0.5 and own.hold_ratios["guidehalf"] > 0.5
    assert own.reach["guidehalf"] == [own.steps_to_reach["guidehalf"]] * 3
    assert own.ratio_intervals["guidehalf"].median == pytest.approx(own.ratios["guidehalf"])
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=s, runs=data, figures=[], report=ReportConfig(),
    )  # fmt: skip
    own_ratio = "| ratio of the actor's own steps to reach to ddpg's | - | - | 0.55 | <= 0.2 |"
    assert own_ratio + " guidehalf: no |" in text
    assert "| ratio of steps to ddpg's | 1 | 0.18 | 0.08 |" in text  # the guide's drives in
    assert "own missions (guided methods) | - | - | 0.55 (0.55 to 0.55) |" in text
    assert [p.name for p in write_figures("cluttered", s, data, tmp_path)][
        0
    ] == "cluttered_reward.png"
    assert summarize(runs()).own is None  # no guide, no extra rows
    plain = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=summarize(runs()), runs=runs(), figures=[], report=ReportConfig(),
    )  # fmt: skip
    assert "actor's own missions" not in plain


def test_per_seed_table_names_the_missions_that_collided():
    from app.experiment.report import ReportConfig

    data = runs()
    data[0].evals[-1].update(collisions=2, collided_missions=[3, 17])
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=summarize(data), runs=data, figures=[], report=ReportConfig(),
    )  # fmt: skip
    assert "20 / 2 / 0 (collided: missions 3, 17) |" in text


def test_the_learners_first_steps_are_reported_per_seed_and_across_seeds():
    """The critic's loss on own rows and the mean Q up to ``learner_steps`` (a seed that never
    learned to drive showed it there first); a run without the metric rows reads n/a."""
    data = runs()
    data[2].collapse["critic_loss_agent"] = [(2_500, 100.0), (10_000, 300.0), (12_500, 9e9)]
    s = summarize(data)
    assert s.seed_figures["ddpg"]["early_critic_loss_agent"][1] == pytest.approx(200.0)
    # ramp(15_000, 20.0): Q rises linearly from -5, so its rows up to 10,000 average 10/3
    assert s.seed_figures["ddpg"]["early_q"][0] == pytest.approx(10 / 3)
    assert s.intervals["ddpg"]["early_critic_loss_agent"].median == pytest.approx(200.0)
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=s, runs=data, figures=[], report=ReportConfig(),
    )  # fmt: skip
    rows = {line.split(" | ")[1]: line for line in text.splitlines() if line.startswith("| ddpg |")}
    assert rows["1"].endswith("| 200, 3.3 |") and rows["0"].endswith("| n/a, 3.3 |")
    assert "| critic's loss on own rows, mean over the first 10,000 steps | 200 (200 to 200)" in (
        text
    )


@pytest.mark.parametrize(
    ("text", "error"),
    [
        ("fd", "NAME=PRESET"),
        ("ddpgfd=ddpg", "taken"),
        ("x=sac", "preset must be one of"),
        ("x=ddpgfd,nosuchfield=1", "nosuchfield"),
        ("x=ddpgfd,demo_pretrain_updates=lots", "not a valid int"),
    ],
)
def test_bad_variants_are_refused_with_a_reason(text, error):
    from app.experiment.runner import parse_variant

    with pytest.raises(ValueError, match=error):
        parse_variant(text)


def test_variant_parsing():
    from app.experiment.runner import Method, parse_variant

    assert parse_variant("fd-pre=ddpgfd,demo_pretrain_updates=10,per_alpha=0.5") == Method(
        "fd-pre", "ddpgfd", ("demo_pretrain_updates=10", "per_alpha=0.5")
    )


def test_holding_the_plateau_ignores_an_early_touch():
    touch = [(s, 6.0 if s <= 1500 else -5.0 if s < 8000 else 6.0) for s in range(0, 20_001, 500)]
    data = [
        RunRecord("ddpg", 0, 1, ramp(12_000, 5.0), [], []),
        RunRecord("ddpgfd", 0, 2, touch, [], []),
    ]
    s = summarize(data)
    assert s.steps_to_reach["ddpgfd"] < 2_000  # the early touch counts as reaching
    assert 7_500 <= s.steps_to_hold["ddpgfd"] <= 8_100  # but it holds only from 8,000
    assert s.hold_ratios["ddpgfd"] == pytest.approx(
        s.steps_to_hold["ddpgfd"] / s.steps_to_reach["ddpg"]
    )
    assert s.steps_to_hold["ddpg"] is not None  # a ramp that stays up holds too


def test_a_curve_that_ends_below_never_holds():
    from app.experiment.report import Band, first_step_holding

    steps = np.array([0.0, 1000, 2000, 3000])
    assert first_step_holding(Band(steps, np.array([0, 5, 5, 0.0]), steps, steps), 4.0) is None
    assert first_step_holding(Band(steps, np.array([5, 0, 5, 5.0]), steps, steps), 4.0) == 2000
    assert first_step_holding(Band(steps, np.array([5, 5, 5, 5.0]), steps, steps), 4.0) == 0


def test_demonstration_share_early_and_over_the_run():
    fd = RunRecord("ddpgfd", 0, 2, ramp(10_000, 5.0), [], [])
    fd.demo_fraction = [(2_000, 0.6), (4_000, 0.4), (8_000, 0.1), (10_000, 0.1)]
    plain = RunRecord("ddpg", 0, 1, ramp(10_000, 5.0), [], [])
    plain.demo_fraction = [(2_000, 0.0), (10_000, 0.0)]
    s = summarize([plain, fd, RunRecord("fd-x", 0, 3, ramp(10_000, 5.0), [], [])])
    assert s.demo_share["ddpgfd"] == pytest.approx((0.5, 0.3))
    assert s.demo_share["ddpg"] == (0.0, 0.0)
    assert s.demo_share["fd-x"] == (None, None)  # no metric rows (an older run)


def served_runs(separated: bool):
    """Five seeds of ddpg and td3fd; td3fd reaches early (far apart when ``separated``)."""
    out = []
    for seed in range(5):
        final = {
            "missions": 100,
            "noise_on": {"missions": 100, "arrivals": 97, "collisions": 1},
            "noise_off": {"missions": 100, "arrivals": 99, "collisions": 0},
        }
        late = 14_000 + 500 * seed
        early = 3_000 + 250 * seed if separated else late - 250
        out.append(RunRecord("ddpg", seed, seed, ramp(late, 5.0), ramp(late, 9.0), evals(20_000)))
        fd = RunRecord("td3fd", seed, 10 + seed, ramp(early, 6.0), ramp(early, 9.0), evals(5_000))
        fd.served = {"step": 5_000, "missions": 20, "arrivals": 20, "collisions": 0, "timeouts": 0}
        fd.final = final
        out.append(fd)
    return out


def test_across_seeds_medians_intervals_and_served_targets(tmp_path):
    s = summarize(served_runs(separated=True))
    assert s.methods[:2] == ["ddpg", "td3fd"] and s.final_missions == 100
    reach = s.intervals["td3fd"]["reach"]
    assert reach.n == 5 and reach.low <= reach.median <= reach.high < 5_000
    assert s.ratio_intervals["td3fd"].high < 0.4
    assert s.intervals["td3fd"]["final_arrivals"].median == 97
    assert s.curve_min["ddpg"][0] == pytest.approx(-5.0, abs=0.1)
    text = render(
        world="cluttered", mode="quick", command="navcoach experiment", machine="m",
        measured="now", demos=1000, summary=s, runs=served_runs(True), figures=[],
        report=ReportConfig(),
    )  # fmt: skip
    assert "## Across seeds: median and 95% bootstrap interval" in text
    reach_row = next(
        line
        for line in text.splitlines()
        if line.startswith("| steps to reach ddpg's plateau (own")
    )
    assert "not distinguishable" not in reach_row
    assert "| td3fd | 5 of 5 | yes |" in text and "| ddpg | 0 of 5 | no |" in text
    crowd_page = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1000,
        summary=s, runs=served_runs(True), figures=[], report=ReportConfig(),
        title="cluttered-crowd-expert1-1000steps",
    )  # fmt: skip
    assert "| td3fd | 5 of 5 | yes |" in crowd_page  # a crowd page names its world's targets
    assert "| 5,000: 20 / 0 / 0 | 97/100, 1 / 99/100, 0 |" in text
    close = summarize(served_runs(separated=False))
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=close, runs=served_runs(False), figures=[], report=ReportConfig(),
    )  # fmt: skip
    reach_row = next(
        line
        for line in text.splitlines()
        if line.startswith("| steps to reach ddpg's plateau (own")
    )
    assert "not distinguishable" in reach_row


def test_selection_round_table_sets_the_periodic_choice_beside_the_served_one():
    runs = served_runs(separated=True)
    lucky, steady = runs[1], runs[3]  # td3fd seeds 0 and 1
    for run in (lucky, steady):
        run.final = {**run.final, "selection": {"missions": 50, "arrivals": 48, "collisions": 1}}
    lucky.periodic_choice = {
        "step": 2_500,
        "final_eval": {"noise_on": {"missions": 100, "arrivals": 75, "collisions": 24}},
    }
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=summarize(runs), runs=runs, figures=[], report=ReportConfig(),
    )  # fmt: skip
    assert "## Selection round" in text
    assert "| td3fd | 0 | 2,500, 75/100, 24 | 5,000, 48/50, 1, 97/100, 1 |" in text
    assert "| td3fd | 1 | the same | 5,000, 48/50, 1, 97/100, 1 |" in text
    assert "| td3fd | 2 |" not in text.split("## Selection round")[1]  # no round, no row


def test_a_page_of_variants_alone_has_no_plateau_and_no_ratios(tmp_path):
    """``--methods none``: two variants on one recording, no ddpg run to measure against."""
    data = [
        RunRecord(name, seed, 10 * k + seed, ramp(3_000, 6.0), ramp(3_000, 25.0), evals(5_000))
        for k, name in enumerate(("a", "b"))
        for seed in range(3)
    ]
    s = summarize(data)
    assert s.methods == ["a", "b"]
    assert s.plateau is None and s.ratios == {"a": None, "b": None}
    figures = write_figures("cluttered", s, data, tmp_path)
    text = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=s, runs=data, figures=figures, report=ReportConfig(), baseline_text="none here",
    )  # fmt: skip
    assert "not trained here; none here." in text
    assert "| a | 0 | 0 | 5,000 |" in text
    assert "| figure | a | b | target | met |" in text  # no empty ddpg column
    assert "| figure | a | b |\n" in text
    assert "ddpg's plateau (" not in text and "over ddpg's" not in text
    assert "not distinguishable" not in text.lower()
    assert "| ddpg |" not in text  # nor a ddpg row in the served-target or per-seed tables


def test_a_method_keeps_its_colour_and_variants_never_take_a_default_ones():
    """ddpg is blue on every page; on a page of variants alone (``--methods none``) the
    first variant is not drawn in ddpg's blue, and no two methods share a colour."""
    from app.experiment.figures import METHOD_COLOURS, _styles

    full = _styles(["ddpg", "ddpgfd", "near", "rate"])
    alone = _styles(["near", "rate"])
    assert full["ddpg"][0] == "tab:blue" and full["ddpgfd"][0] == "tab:red"
    assert alone["near"][0] == full["near"][0]
    assert not {c for c, _ in alone.values()} & set(METHOD_COLOURS.values())
    assert len({c for c, _ in full.values()}) == 4


def test_the_served_target_is_not_met_while_seeds_are_not_run():
    """Issue 13's corridor target is every seed of the experiment: a control trained on 2 of
    its 5 seeds (``--train-seeds``) that meets it on both has not met it."""
    from app.experiment.report import ReportConfig

    data = [r for r in served_runs(separated=True) if r.method == "ddpg" or r.seed < 2]
    page = {
        planned: render(
            world="corridor",
            mode="quick",
            command="c",
            machine="m",
            measured="now",
            demos=1,
            summary=summarize(data),
            runs=data,
            figures=[],
            report=ReportConfig(),
            planned_seeds=planned,
        )
        for planned in (2, 5)
    }
    assert "| td3fd | 2 of 2 | yes |" in page[2]
    assert "| td3fd | 2 of 2 (3 not run) | no |" in page[5]
    assert "| ddpg | 0 of 5 | no |" in page[5]
    assert "median step over seeds | 20,000 | 5,000 |" in page[5]  # whole steps, not 5,000.0


def test_a_run_stopped_before_its_first_evaluation_is_left_out_not_counted_as_never():
    """Session 37 stopped a seed at its cutoff at step 1,131, before any evaluation: counted
    in, it was a seed that never got a collision-free evaluation (infinity in the interval),
    though nothing of it was measured. A failed or finished run stays in, measured as it is."""
    data = runs()
    stopped = RunRecord("ddpgfd", 3, 13, ramp(3_000, 6.0, last=1_000), [], [], status="stopped")
    unstarted = RunRecord("ddpgfd", 4, 14, [], [], [], status="queued")
    failed = RunRecord("ddpg", 3, 3, ramp(15_000, 5.0, last=1_000), [], [], status="failed")
    measured, unevaluated = split_unevaluated([*data, stopped, unstarted, failed])
    assert unevaluated == [stopped, unstarted]
    assert measured == [*data, failed]
    summary = summarize([*data, stopped])
    assert summary.seed_figures["ddpgfd"]["collision_free"][3] == float("inf")  # what it cost
    clean = summarize(split_unevaluated([*data, stopped])[0])
    assert len(clean.seed_figures["ddpgfd"]["collision_free"]) == 3
    page = render(
        world="cluttered", mode="quick", command="c", machine="m", measured="now", demos=1,
        summary=clean, runs=data, figures=[], report=ReportConfig(),
        unevaluated=[stopped, unstarted],
    )  # fmt: skip
    assert "ddpgfd seed 3 (stopped at step 1,000), ddpgfd seed 4." in page
