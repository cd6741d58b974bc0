"""``navcoach crowd``: synthetic keyboard players of several personas play at the same time.

Each player creates its own player over HTTP, joins ``/ws/control`` as a ``crowd`` driver
with its persona (stored in each episode's ``meta``; crowd episodes are demonstrations a
learner takes with ``--demo-sources crowd`` and never rank on the leaderboard), and sends
only what the game page sends for held keys (``keyboard.py``). It looks at the newest
``state``, decides which keys to hold (``personas.py``), presses them one reaction time later,
and looks again. After a mission ends it reads the card for a moment and starts the next;
a quitter closes the game halfway and joins again, as a reloaded page does.

While they play a progress line goes to stderr every few seconds. At the end the command
prints what each persona did, the step rate each player got while holding keys (the server
steps a held key every 0.1 s: 10 steps/s), and whether the server's pool grew by exactly the
steps the players saw (``/api/pool/stats``).

(About 430 lines: one player's life, from the join and its retries to the quit and the
rejoin, has to be read in one piece to see that it is what a page does; the keyboard and
the personas live apart.)
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import statistics
import sys
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from app.client.game_client import (
    GameClient,
    GameRefused,
    ViewWatcher,
    create_player,
    http_json,
)
from app.client.keyboard import Keyboard
from app.client.personas import (
    DEFAULT_MIX,
    PERSONAS,
    Mind,
    Persona,
    assign,
    draw,
    format_mix,
    parse_mix,
)

SOURCE = "crowd"
TARGET_RATE = 10.0
"""Steps per second the server takes while a key is held (one per 0.1 s control step)."""
RATE_TOLERANCE = 0.95
"""A player holds the target rate above 95 % of it (as ``navcoach bench serve`` counts)."""
LISTEN_TIMEOUT_S = 120.0
"""Longest silence from the server a player waits out (it sends nothing while no key is held)."""
END_TIMEOUT_S = 30.0
"""How long a player waits for the mission-end card after the last step."""
LEAVE_DRAIN_S = 0.4
"""A quitter's keys are released (``stop``) this long before it hangs up, so a step already
under way still reaches it (the page releases keys when its tab is hidden, before unload)."""
ARRIVAL_S = 3.0
"""Players arrive over this many seconds (uniform), as people open a page, not all in the
same millisecond: the server builds each new player's world as it joins."""
JOIN_TIMEOUT_S = 60.0
"""How long a player waits for its game to start. Not retried on expiry: the server may
still be building the world of a join it gave up on, and a second join would take a second
seat (a first bench run on a loaded machine was refused as full that way)."""
JOIN_ATTEMPTS = 20
BUSY_RETRY_S = (0.2, 1.0)
"""Wait (s, uniform) before joining again after a ``busy`` refusal: a crowd joining at
once with one bot token is checked one join at a time until the server knows the token."""
STORE_TIMEOUT_S = 30.0
"""How long the summary waits for the server's writer to store the last steps."""


@dataclass
class PlayerResult:
    """What one synthetic player did and saw."""

    index: int
    persona: str
    outcomes: list[str] = field(default_factory=list)
    """One per mission: the server's outcome, or ``quit`` for a mission it left."""
    steps: int = 0
    """State messages received: the steps the server took in this player's world."""
    step_times: list[tuple[float, int]] = field(default_factory=list)
    """(monotonic receipt time, key-hold window) of every step."""
    error: str | None = None

    def rate(self) -> float | None:
        """Steps per second while keys were held: within each hold window, the steps after
        the first over the time from the first to the last (None: no window had two)."""
        spans: dict[int, list[float]] = {}
        for at, window in self.step_times:
            spans.setdefault(window, []).append(at)
        gaps = sum(len(t) - 1 for t in spans.values())
        seconds = sum(t[-1] - t[0] for t in spans.values())
        return gaps / seconds if seconds > 0 else None


@dataclass
class CrowdProgress:
    """Shared counters for the progress line."""

    started: float = field(default_factory=time.monotonic)
    steps: int = 0
    outcomes: Counter = field(default_factory=Counter)
    budget: int | None = None
    """Steps the whole crowd plays before every player leaves (None: no limit)."""

    def spent(self) -> bool:
        return self.budget is not None and self.steps >= self.budget

    def line(self, players: int, missions: int) -> str:
        elapsed = time.monotonic() - self.started
        done = sum(self.outcomes.values())
        counts = ", ".join(f"{k} {v}" for k, v in sorted(self.outcomes.items())) or "none yet"
        # with a step budget the missions' bound is only a backstop: the budget is the goal
        steps, missions_done = (
            (f"{self.steps}/{self.budget}", f"{done}")
            if self.budget is not None
            else (f"{self.steps}", f"{done}/{missions}")
        )
        return (
            f"[{elapsed:5.0f} s] {players} players, {steps} steps "
            f"({self.steps / max(elapsed, 1e-9):.0f}/s), missions {missions_done}: {counts}"
        )


class Seat:
    """One connection to the game: a listener keeps the newest observation and the end of
    the mission while the player loop decides."""

    def __init__(self, client: GameClient, result: PlayerResult, progress: CrowdProgress):
        self.client = client
        self.keyboard = Keyboard(client)
        self.result = result
        self.progress = progress
        self.obs = np.asarray(client.mission["obs"], dtype=np.float32)
        self.mission_steps = 0
        self.over = False
        self.ended: asyncio.Future | None = None
        self.started = asyncio.Event()
        self._listener: asyncio.Task | None = None

    async def start(self) -> Seat:
        await self.keyboard.__aenter__()
        self.ended = asyncio.get_running_loop().create_future()
        self._listener = asyncio.create_task(self._listen())
        return self

    async def leave(self) -> None:
        """Stop the key repeat and the listener, and hang up."""
        await self.keyboard.__aexit__(None, None, None)
        if self._listener is not None:
            self._listener.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._listener
        await self.client.close()

    async def _listen(self) -> None:
        while True:
            message = await self.client.recv(timeout=LISTEN_TIMEOUT_S)
            kind = message["type"]
            if kind == "state":
                self.result.steps += 1
                self.progress.steps += 1
                self.mission_steps += 1
                self.result.step_times.append((time.monotonic(), self.keyboard.windows))
                self.obs = np.asarray(message["obs"], dtype=np.float32)
                self.over = self.over or message["outcome"] is not None
            elif kind == "mission":
                self.obs = np.asarray(message["obs"], dtype=np.float32)
                self.mission_steps, self.over = 0, False
                self.ended = asyncio.get_running_loop().create_future()
                self.started.set()
            elif kind == "episode_end" and self.ended is not None and not self.ended.done():
                self.ended.set_result(message)

    def check(self) -> None:
        """Re-raise what ended the listener (the server closed the game, ...)."""
        if self._listener is not None and self._listener.done():
            self._listener.result()

    async def next_mission(self) -> None:
        self.started.clear()
        await self.client.send({"type": "new_mission"})
        await asyncio.wait_for(self.started.wait(), END_TIMEOUT_S)


async def drive_mission(seat: Seat, persona: Persona, mind: Mind, rng: np.random.Generator) -> str:
    """Look, decide, press one reaction later, until the mission ends or the player leaves;
    returns the outcome (``quit`` when it left: a quitter's whim, or the crowd's step budget
    spent, as when a recording closes while people are mid-mission)."""
    while not seat.over:
        seat.check()
        quits = mind.quit_after is not None and seat.mission_steps >= mind.quit_after
        if quits or seat.progress.spent():
            await seat.keyboard.release_all()
            await asyncio.sleep(LEAVE_DRAIN_S)
            return "quit"
        keys = persona.decide(seat.obs, mind, time.monotonic(), rng)
        await asyncio.sleep(persona.react_s(mind, rng))
        if not seat.over:
            await seat.keyboard.hold(keys)
    await seat.keyboard.release_all()
    assert seat.ended is not None
    end = await asyncio.wait_for(seat.ended, END_TIMEOUT_S)
    return end["outcome"]


async def play_player(
    url: str,
    index: int,
    persona: Persona,
    seed: int,
    *,
    world: str,
    missions: int,
    progress: CrowdProgress,
    views: bool = False,
    bot_token: str | None = None,
) -> PlayerResult:
    """One synthetic player: up to ``missions`` missions (fewer once the budget is spent)."""
    rng = np.random.default_rng(seed)
    result = PlayerResult(index, persona.name)
    await asyncio.sleep(float(rng.uniform(0.0, ARRIVAL_S)))
    info = await asyncio.to_thread(create_player, url, f"crowd-{persona.name}-{index}")
    fields = {"persona": persona.name, **({"bot_token": bot_token} if bot_token else {})}
    seat: Seat | None = None
    view: ViewWatcher | None = None
    try:
        while len(result.outcomes) < missions:
            if progress.spent():
                break
            if seat is None:
                client = await join(url, info["token"], world, fields, rng)
                if views:
                    view = ViewWatcher(url, client.welcome["view"])
                    await view.open()
                seat = await Seat(client, result, progress).start()
            elif result.outcomes:
                await asyncio.sleep(draw(rng, persona.card_s))
                await seat.next_mission()
            outcome = await drive_mission(seat, persona, persona.new_mind(rng), rng)
            result.outcomes.append(outcome)
            progress.outcomes[outcome] += 1
            if outcome == "quit":
                await _leave(seat, view)
                seat = view = None
    except Exception as exc:  # noqa: BLE001 - one player's failure is reported, not fatal
        result.error = f"{type(exc).__name__}: {exc}"
    finally:
        await _leave(seat, view)
    return result


async def join(url: str, token: str, world: str, fields: dict, rng) -> GameClient:
    """Join as a crowd driver, waiting for the welcome as a page does (a loaded server builds
    many worlds at once); a join refused as ``busy`` (the server checking another player's
    bot token) is tried again after a short random wait."""
    for _ in range(JOIN_ATTEMPTS - 1):
        client = GameClient(url, token, world, driver=SOURCE, join_fields=fields)
        try:
            await client.connect(JOIN_TIMEOUT_S)
            return client
        except GameRefused as refused:
            await client.close()
            if refused.code != "busy":
                raise
        await asyncio.sleep(float(rng.uniform(*BUSY_RETRY_S)))
    client = GameClient(url, token, world, driver=SOURCE, join_fields=fields)
    await client.connect(JOIN_TIMEOUT_S)
    return client


async def _leave(seat: Seat | None, view: ViewWatcher | None) -> None:
    if seat is not None:
        await seat.leave()
    if view is not None:
        await view.close()


def stored_crowd_steps(url: str, world: str) -> int:
    """Crowd steps of ``world`` in the server's pool (``/api/pool/stats``)."""
    worlds = http_json(url.rstrip("/") + "/api/pool/stats?recent=0")["worlds"]
    if world not in worlds:
        raise ValueError(f"the server has no world {world!r}; it has {', '.join(worlds)}")
    return int(worlds[world]["transitions"].get(SOURCE, 0))


@dataclass
class CrowdRun:
    """What a crowd did: per player, the pool's growth, and the wall time."""

    players: list[PlayerResult]
    stored: int
    """How much the server's pool of crowd steps of the world grew meanwhile."""
    seconds: float

    @property
    def steps(self) -> int:
        return sum(p.steps for p in self.players)

    def rates(self) -> list[float]:
        return [r for r in (p.rate() for p in self.players) if r is not None]

    def at_rate(self) -> int:
        """Players whose step rate while holding keys reached the target."""
        return sum(r >= RATE_TOLERANCE * TARGET_RATE for r in self.rates())


async def play_crowd(
    url: str,
    mix: dict[str, float],
    players: int,
    missions: int,
    *,
    world: str = "cluttered",
    seed: int = 0,
    views: bool = False,
    bot_token: str | None = None,
    steps: int | None = None,
    progress_s: float = 5.0,
) -> CrowdRun:
    """``players`` players of ``mix`` at once, ``missions`` each, or until the crowd has
    played ``steps`` steps: then each leaves mid-mission (a few steps in flight still land,
    about one reaction time's worth per player), so a recording's size is what was asked
    for, not that plus every player's unfinished mission."""
    names = assign(mix, players, np.random.default_rng([seed, players]))
    before = await asyncio.to_thread(stored_crowd_steps, url, world)
    progress = CrowdProgress(budget=steps)

    async def report() -> None:
        while True:
            await asyncio.sleep(progress_s)
            print(progress.line(players, players * missions), file=sys.stderr, flush=True)

    reporter = asyncio.create_task(report())
    try:
        results = await asyncio.gather(
            *(
                play_player(
                    url,
                    index,
                    PERSONAS[name](),
                    int(np.random.SeedSequence([seed, index]).generate_state(1)[0]),
                    world=world,
                    missions=missions,
                    progress=progress,
                    views=views,
                    bot_token=bot_token,
                )
                for index, name in enumerate(names)
            )
        )
    finally:
        reporter.cancel()
    seconds = time.monotonic() - progress.started
    played = sum(r.steps for r in results)
    deadline = time.monotonic() + STORE_TIMEOUT_S
    stored = await asyncio.to_thread(stored_crowd_steps, url, world) - before
    while stored < played and time.monotonic() < deadline:
        await asyncio.sleep(0.5)
        stored = await asyncio.to_thread(stored_crowd_steps, url, world) - before
    return CrowdRun(list(results), stored, seconds)


def summary_lines(run: CrowdRun) -> list[str]:
    """The crowd's result as markdown: per persona, then the two targets."""
    lines = [
        "| persona | players | missions | arrived | collided | timeout | quit | steps "
        "| steps/s while held (min / median) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in PERSONAS:
        group = [p for p in run.players if p.persona == name]
        if not group:
            continue
        outcomes = Counter(o for p in group for o in p.outcomes)
        rates = [r for r in (p.rate() for p in group) if r is not None]
        rate = f"{min(rates):.2f} / {statistics.median(rates):.2f}" if rates else "-"
        lines.append(
            f"| {name} | {len(group)} | {sum(outcomes.values())} | {outcomes['arrived']} "
            f"| {outcomes['collided']} | {outcomes['timeout']} | {outcomes['quit']} "
            f"| {sum(p.steps for p in group)} | {rate} |"
        )
    rates = run.rates()
    lines += [
        "",
        f"- {len(run.players)} players, {run.steps} steps in {run.seconds:.0f} s; "
        f"{run.at_rate()} of {len(rates)} players with a hold of two steps or more reached "
        f"{RATE_TOLERANCE * TARGET_RATE:g} steps/s while holding keys (lowest "
        f"{min(rates, default=float('nan')):.2f}).",
        f"- The pool's crowd steps grew by {run.stored}; the players saw {run.steps} steps"
        f" ({'equal' if run.stored == run.steps else 'NOT equal'}).",
    ]
    errors = [f"player {p.index} ({p.persona}): {p.error}" for p in run.players if p.error]
    lines += [f"- {e}" for e in errors]
    return lines


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the server's base URL")
    parser.add_argument("--players", type=int, default=10, help="players at once")
    parser.add_argument(
        "--mix",
        default=format_mix(DEFAULT_MIX),
        help=f"shares of the personas {', '.join(PERSONAS)}, summing to 1 "
        f"(default {format_mix(DEFAULT_MIX)})",
    )
    parser.add_argument("--episodes", type=int, default=1, help="missions per player")
    parser.add_argument(
        "--steps", type=int, default=None,
        help="stop once the crowd has played this many steps (players leave mid-mission)",
    )  # fmt: skip
    parser.add_argument("--world", default="cluttered", help="world to play in")
    parser.add_argument("--seed", type=int, default=0, help="seed of personas and choices")
    parser.add_argument(
        "--views", action="store_true", help="also open each game's 3-D view, as a page does"
    )
    parser.add_argument(
        "--bot-token",
        default=None,
        help="the operator token, for a server with NAVCOACH_BOT_DRIVERS=operator",
    )


def check_args(args: argparse.Namespace) -> dict[str, float]:
    """Bad input at the CLI boundary: raises ``ValueError`` saying which flag and why."""
    for name in ("players", "episodes", "steps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise ValueError(f"--{name} must be at least 1, got {getattr(args, name)}")
    return parse_mix(args.mix)


def run(args: argparse.Namespace) -> int:
    mix = check_args(args)
    result = asyncio.run(
        play_crowd(
            args.url,
            mix,
            args.players,
            args.episodes,
            world=args.world,
            seed=args.seed,
            views=args.views,
            bot_token=args.bot_token,
            steps=args.steps,
        )
    )
    print("\n".join(summary_lines(result)))
    failed = any(p.error for p in result.players) or result.stored != result.steps
    return 1 if failed else 0
