from __future__ import annotations

import pytest

from app.learner.config import (
    CROWD_SWITCHES,
    PRESETS,
    LearnerConfig,
    LearnerConfigError,
    parse_override,
    preset_config,
)


def test_defaults_are_the_released_codes():
    c = LearnerConfig()
    assert (c.gamma, c.tau, c.batch_size, c.buffer_size, c.updates_per_step) == (
        0.90,
        0.01,
        512,
        1_000_000,
        0.2,
    )
    assert (c.per_alpha, c.per_lambda, c.per_eps, c.per_eps_demo) == (0.3, 0.2, 0.2, 0.4)
    assert (c.actor_lr, c.critic_lr, c.hidden) == (1e-4, 1e-4, 500)


def test_presets_differ_only_in_configuration():
    ddpg, ddpgfd = preset_config("ddpg"), preset_config("ddpgfd")
    diff = {k for k, v in ddpg.to_dict().items() if ddpgfd.to_dict()[k] != v}
    assert diff == {"per_alpha", "use_demos"}
    assert ddpg.per_alpha == 0.0 and not ddpg.use_demos
    assert set(PRESETS) == {"ddpg", "ddpgfd", "td3", "td3fd", "td3fd-crowd"}
    assert preset_config("ddpgfd", hidden=32).hidden == 32


def test_td3_presets_are_ddpg_and_ddpgfd_with_the_three_switches_on():
    """The paper's two methods keep every switch off; TD3's differ from them in TD3's three."""
    switches = {"twin_critics", "target_noise", "policy_delay"}
    for paper, td3 in (("ddpg", "td3"), ("ddpgfd", "td3fd")):
        a, b = preset_config(paper).to_dict(), preset_config(td3).to_dict()
        assert {k for k in a if a[k] != b[k]} == switches
        assert (a["twin_critics"], a["target_noise"], a["policy_delay"]) == (False, 0.0, 1)
        assert (b["twin_critics"], b["target_noise"], b["policy_delay"]) == (True, 0.2, 2)


def test_the_crowd_preset_is_td3fd_with_its_switches_as_the_experiments_ran_it():
    """docs/results/ session 13 measured it as ``--variant td3fd-crowd-g98q10=td3fd-crowd,...``
    on top of session 12's ``td3fd-warm-preact-n5q=td3fd,...``, and session 17 added the
    turn's rate term as ``rate-turn=td3fd-crowd,actor_rate_weight=0.05,
    actor_rate_turn_only=true``, and session 24 near starts as
    ``near=td3fd-crowd,near_start_share=0.3``, and session 25 more updates as
    ``u05=td3fd-crowd,updates_per_step=0.5``: the preset must be that configuration, or its
    figures do not describe it."""
    crowd, td3fd = preset_config("td3fd-crowd").to_dict(), preset_config("td3fd").to_dict()
    assert {k: crowd[k] for k in crowd if crowd[k] != td3fd[k]} == CROWD_SWITCHES
    experiment = (
        "warmup_self_play_steps=1000,actor_preact_weight=0.0005,n_step=5,demo_quality_min=0.1,"
        "gamma=0.98,actor_rate_weight=0.05,actor_rate_turn_only=true,near_start_share=0.3,"
        "updates_per_step=0.5"
    )
    overrides = dict(parse_override(kv) for kv in experiment.split(","))
    assert preset_config("td3fd", **overrides) == preset_config("td3fd-crowd")


def test_round_trip_and_validation_name_the_field():
    c = preset_config("ddpgfd", hidden=64)
    assert LearnerConfig.from_dict(c.to_dict()) == c
    with pytest.raises(LearnerConfigError, match="'gamma'"):
        LearnerConfig(gamma=1.5)
    with pytest.raises(LearnerConfigError, match="'hidden'"):
        LearnerConfig(hidden=0)
    with pytest.raises(LearnerConfigError, match="'noise'"):
        LearnerConfig(noise="uniform")
    with pytest.raises(LearnerConfigError, match="'update_precision' must be one of"):
        LearnerConfig(update_precision="float16")
    with pytest.raises(LearnerConfigError, match="unknown learner config field.*twin_critics"):
        LearnerConfig.from_dict({"lr": 1})
    with pytest.raises(LearnerConfigError, match="'policy_delay' must be > 0"):
        LearnerConfig(policy_delay=0)
    with pytest.raises(LearnerConfigError, match="'target_noise' must be >= 0"):
        LearnerConfig(target_noise=-0.1)
    with pytest.raises(LearnerConfigError, match="'device' must be one of"):
        LearnerConfig(device="tpu")
    with pytest.raises(LearnerConfigError, match="'heading_input' must be one of"):
        LearnerConfig(heading_input="degrees")
    with pytest.raises(LearnerConfigError, match="'batch_size' must be int"):
        LearnerConfig(batch_size=2.5)
    with pytest.raises(LearnerConfigError, match="unknown preset"):
        preset_config("td4")
    with pytest.raises(LearnerConfigError, match="'bc_decay_updates' needs 'bc_weight'"):
        LearnerConfig(bc_decay_updates=100)
    with pytest.raises(LearnerConfigError, match="'bc_decay_updates' must be >= 0"):
        LearnerConfig(bc_weight=0.4, bc_decay_updates=-1)
    for field in ("actor_lr", "noise_sigma", "reward_scale"):  # NaN passes every "> 0" check
        for bad in (float("nan"), float("inf")):
            with pytest.raises(LearnerConfigError, match=f"'{field}' must be a finite number"):
                LearnerConfig(**{field: bad})
    with pytest.raises(LearnerConfigError, match="'reward_scale' must be > 0"):
        LearnerConfig(reward_scale=0)
    with pytest.raises(LearnerConfigError, match="'demo_share_max' must be > 0"):
        LearnerConfig(demo_share_max=0)
    with pytest.raises(LearnerConfigError, match="'demo_share_max' must be in"):
        LearnerConfig(demo_share_max=1.5)
    with pytest.raises(LearnerConfigError, match="'near_start_share' must be in"):
        LearnerConfig(near_start_share=-0.1)
    with pytest.raises(LearnerConfigError, match="'near_start_range' must be > 0"):
        LearnerConfig(near_start_range=0)
    with pytest.raises(LearnerConfigError, match="'actor_rate_weight' must be >= 0"):
        LearnerConfig(actor_rate_weight=-1.0)
    with pytest.raises(LearnerConfigError, match="'hindsight_demos' needs 'hindsight_goals'"):
        LearnerConfig(hindsight_demos=True)
    assert issubclass(LearnerConfigError, ValueError)


def test_command_line_overrides_are_typed():
    assert parse_override("hidden=32") == ("hidden", 32)
    assert parse_override("per-alpha=0.5") == ("per_alpha", 0.5)
    assert parse_override("use_demos=false") == ("use_demos", False)
    with pytest.raises(LearnerConfigError, match="not a valid int"):
        parse_override("hidden=big")
    with pytest.raises(LearnerConfigError, match="KEY=VALUE"):
        parse_override("nonsense")
