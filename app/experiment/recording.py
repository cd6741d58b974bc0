"""How an experiment records its demonstrations: a ``navcoach serve`` child of its own, and
scripted players (``navcoach bot``'s demonstrator) or a crowd of keyboard personas
(``navcoach crowd``) driving through the game websocket, exactly the path a browser takes,
until the pool holds enough of their steps in the world.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Iterator

from app import launch
from app.experiment.runner import ExperimentConfig, experiment_settings, log
from app.storage.pool import Pool
from app.storage.records import StateConflict


@contextlib.contextmanager
def game_server(config: ExperimentConfig) -> Iterator[str]:
    """A ``navcoach serve`` child on a free loopback port, for the scripted players."""
    with launch.ServedChild(experiment_settings(config), config.data_dir / "server.log") as child:
        yield child.url


def record_demonstrations(config: ExperimentConfig, pool: Pool) -> int:
    """Let scripted players (or the crowd of ``config.crowd_mix``) drive through the game
    until the pool holds enough of their steps in this world; returns how many it holds."""
    source = config.demo_source
    have = pool.counts_by_source(config.world).get(source, 0)
    if have >= config.demo_transitions:
        log(f"pool already holds {have} {source} steps of {config.world}: not recording")
        return have
    log(f"recording {config.demo_transitions - have} {source} steps through the game websocket")
    with game_server(config) as url:
        asyncio.run(
            _crowd_until(config, pool, url, config.demo_transitions - have)
            if config.crowd_mix
            else _play_until(config, pool, url)
        )
    # The server stores steps in batches; its shutdown flushed them.
    return pool.counts_by_source(config.world).get(source, 0)


def exclude_personas(config: ExperimentConfig, pool: Pool) -> int:
    """Exclude every crowd player of ``config.excluded_personas`` from training, through the
    moderation an operator uses (an audit entry each); returns how many players are out.
    Again after a restart: a player excluded already is left as it is."""
    excluded = 0
    for player, persona in sorted(pool.crowd_personas(config.world).items()):
        if persona not in config.excluded_personas:
            continue
        with contextlib.suppress(StateConflict):  # excluded by an earlier start of this one
            pool.exclude(
                "player",
                player,
                operator="navcoach experiment",
                reason=f"persona {persona} (--exclude-persona)",
            )
        excluded += 1
    if config.excluded_personas:
        log(f"{excluded} crowd players of {', '.join(config.excluded_personas)} excluded")
    return excluded


def _enough(config: ExperimentConfig, pool: Pool) -> bool:
    have = pool.counts_by_source(config.world).get(config.demo_source, 0)
    return have >= config.demo_transitions


async def _crowd_until(config: ExperimentConfig, pool: Pool, url: str, missing: int) -> None:
    """``navcoach crowd`` players of the mix until they have played ``missing`` steps
    (they leave mid-mission then: a dose of 1,000 steps is about 1,000, not 1,000 plus ten
    players' unfinished missions, which made it 3,700-4,200)."""
    from app.client.crowd import play_crowd, summary_lines
    from app.client.personas import parse_mix

    assert config.crowd_mix is not None
    run = await play_crowd(
        url,
        parse_mix(config.crowd_mix),
        config.crowd_players,
        CROWD_MISSIONS_MAX,
        world=config.world,
        steps=missing,
        progress_s=config.status_every_s,
    )
    for line in summary_lines(run):
        log(line)
    # a player that could not join is a smaller crowd; a step lost or not enough is not
    if run.stored != run.steps or not _enough(config, pool):
        raise RuntimeError("the crowd did not record its demonstrations; see the lines above")


async def _play_until(config: ExperimentConfig, pool: Pool, url: str) -> None:
    from app.client.game_client import GameClient, create_player
    from app.game.demonstrator import ScriptedDemonstrator

    def enough() -> bool:
        return _enough(config, pool)

    async def player(index: int) -> None:
        info = await asyncio.to_thread(create_player, url, f"scripted-{index}")
        client = GameClient(url, info["token"], world=config.world, driver="scripted")
        await client.connect()
        try:
            first = True
            while not await asyncio.to_thread(enough):
                if not first:
                    await client.next_mission()
                first = False
                end = await client.play_episode(ScriptedDemonstrator())
                log(f"scripted player {index}: {end['outcome']} in {end['steps']} steps")
        finally:
            await client.close()

    await asyncio.gather(*(player(i) for i in range(config.demo_clients)))


CROWD_MISSIONS_MAX = 10_000
"""Missions per crowd player while recording: a bound never reached, recording stops once
the pool holds enough crowd steps."""
