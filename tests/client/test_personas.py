"""Personas: the mix is checked at the CLI boundary, shared out exactly and reproducibly,
and each persona's choices follow its description on real observations."""

from __future__ import annotations

import numpy as np
import pytest

from app.cli import main
from app.client.personas import (
    DEFAULT_MIX,
    PERSONAS,
    Expert,
    Griefer,
    Jittery,
    Novice,
    Quitter,
    Reckless,
    assign,
    format_mix,
    parse_mix,
)
from app.game import layout
from app.game.env import NavEnv


@pytest.mark.parametrize(
    "text, problem",
    [
        ("expert=0.5,wizard=0.5", "unknown persona 'wizard'; choose from expert, novice"),
        ("expert=0.5,novice=0.4", "sum to 0.9, not 1"),
        ("expert=0.6,novice=0.6", "sum to 1.2, not 1"),
        ("expert=1.5,novice=-0.5", "between 0 and 1"),
        ("expert=half", "must be a number"),
        ("expert", "NAME=SHARE"),
        ("expert=0.5,expert=0.5", "named twice"),
    ],
)
def test_a_bad_mix_is_a_clear_cli_error(text, problem, capsys):
    with pytest.raises(ValueError, match=problem):
        parse_mix(text)
    assert main(["crowd", "--mix", text]) == 2
    assert problem in capsys.readouterr().err


@pytest.mark.parametrize("flag", ["--players", "--episodes", "--steps"])
def test_no_players_or_no_missions_is_a_cli_error(flag, capsys):
    assert main(["crowd", flag, "0"]) == 2
    assert f"{flag} must be at least 1" in capsys.readouterr().err


def test_the_default_mix_is_stated_and_valid():
    assert parse_mix(format_mix(DEFAULT_MIX)) == DEFAULT_MIX
    assert format_mix(DEFAULT_MIX) == "expert=0.2,novice=0.4,reckless=0.2,jittery=0.1,griefer=0.1"
    assert set(PERSONAS) == {"expert", "novice", "reckless", "jittery", "griefer", "quitter"}


def test_assign_shares_out_exactly_and_reproducibly():
    names = assign(DEFAULT_MIX, 30, np.random.default_rng(0))
    assert {n: names.count(n) for n in DEFAULT_MIX} == {
        "expert": 6, "novice": 12, "reckless": 6, "jittery": 3, "griefer": 3,
    }  # fmt: skip
    assert names == assign(DEFAULT_MIX, 30, np.random.default_rng(0))
    assert names != assign(DEFAULT_MIX, 30, np.random.default_rng(1))
    thirds = assign(
        {"expert": 1 / 3, "novice": 1 / 3, "reckless": 1 / 3}, 4, np.random.default_rng(0)
    )
    assert len(thirds) == 4 and len(set(thirds)) == 3  # the remainder goes somewhere, once


@pytest.fixture(scope="module")
def observations() -> list[np.ndarray]:
    """Observations along a scripted drive in the cluttered world (real laser, real goal)."""
    from app.game.demonstrator import ScriptedDemonstrator

    env, demo = NavEnv("cluttered"), ScriptedDemonstrator()
    obs, _ = env.reset(seed=5)
    seen = [obs]
    for _ in range(120):
        obs, _, term, trunc, _ = env.step(demo.act(obs))
        seen.append(obs)
        if term or trunc:
            break
    env.close()
    return seen


def keys_over(persona, observations, seed=0):
    rng = np.random.default_rng(seed)
    mind = persona.new_mind(rng)
    return [persona.decide(obs, mind, float(i), rng) for i, obs in enumerate(observations)]


def test_the_same_seed_makes_the_same_choices(observations):
    for cls in PERSONAS.values():
        assert keys_over(cls(), observations, 3) == keys_over(cls(), observations, 3)


def test_the_expert_drives_at_full_speed_and_the_novice_creeps(observations):
    expert = keys_over(Expert(), observations)
    novice = keys_over(Novice(pause_chance=0.0), observations)
    assert sum("up" in k for k in expert) > len(expert) / 2
    assert sum("up" in k for k in novice) < sum("down" in k for k in novice)


def test_the_novice_pauses_with_no_key_held(observations):
    keys = keys_over(Novice(pause_chance=1.0, pause_s=(5.0, 5.0)), observations)
    assert keys[:5] == [frozenset()] * 5  # a pause of 5 s at one decision a second


def test_the_reckless_player_never_creeps(observations):
    keys = keys_over(Reckless(), observations)
    assert not any("down" in k for k in keys)
    assert sum("up" in k for k in keys) >= sum("up" in k for k in keys_over(Expert(), observations))


def test_the_jittery_player_taps_and_sometimes_turns_the_wrong_way(observations):
    persona = Jittery(wrong_way=1.0)
    rng = np.random.default_rng(0)
    mind = persona.new_mind(rng)
    plain = Expert().new_mind(rng)
    for i, obs in enumerate(observations[:40]):
        keys = persona.decide(obs, mind, float(i), rng)
        if i % 2:
            assert keys == frozenset()  # every other decision lets go
            assert persona.react_s(mind, rng) <= persona.tap_s[1]
            continue
        meant = Expert().keys_for(*mind.controller.act(obs), plain)
        for a, b in (("left", "right"), ("right", "left")):
            if a in meant:
                assert b in keys and a not in keys


def test_the_griefer_rams_the_nearest_obstacle_or_idles(observations):
    rammer, idler = Griefer(ram_share=1.0), Griefer(ram_share=0.0, idle_chance=0.0)
    for obs in observations:
        keys = keys_over(rammer, [obs])[0]
        nearest = Griefer._beam_angles[int(np.argmin(obs[layout.LASER]))]
        expected = "up" if abs(nearest) <= rammer.aim_rad else "left" if nearest > 0 else "right"
        assert keys == frozenset({expected})
    assert set(keys_over(idler, observations)) == {frozenset({"left"})}


def test_the_quitter_plans_to_leave_in_most_missions():
    rng = np.random.default_rng(0)
    plans = [Quitter().new_mind(rng).quit_after for _ in range(200)]
    left = [p for p in plans if p is not None]
    assert 0.6 < len(left) / len(plans) < 0.8 and all(20 <= p <= 150 for p in left)
    assert all(Expert().new_mind(rng).quit_after is None for _ in range(20))


def test_a_player_who_wants_to_move_a_little_presses_the_nearest_key():
    """The controller's small wishes (slow ahead, a slight turn) are below every key's
    threshold; pressing nothing would leave the robot and the screen unchanged forever (a
    jittery bench player stood still for two minutes that way)."""
    expert, mind = Expert(), Expert().new_mind(np.random.default_rng(0))
    assert expert.keys_for(0.05, 0.02, mind) == frozenset({"down"})
    assert expert.keys_for(0.0, -0.1, mind) == frozenset({"right"})
    assert expert.keys_for(0.0, 0.0, mind) == frozenset()
