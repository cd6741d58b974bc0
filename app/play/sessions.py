"""Game sessions: one world per browser tab, stepped in real time by one tick thread per lane
(``game_lanes``).

Why one thread: a pybullet step holds the GIL, so threads would not run worlds in parallel;
one loop that steps each session when its 0.1 s is due keeps pacing exact, never blocks the
web server's event loop for longer than one step, and owns every env (no locks around
pybullet). Sessions talk to the outside through three narrow doors: ``on_input`` and
``command`` (called from the websocket handler), ``send`` (a callback given at creation, fed
JSON strings from this thread), and the viser views attached by ``viser_scene``.

A session only steps while its player is driving: inputs younger than ``input_timeout_s``
(or the AI at the wheel). Releasing every key (``stop``) or losing the connection halts the
robot at once or within that timeout, and the idle time costs no steps and stores nothing.
"""

from __future__ import annotations

import logging
import math
import secrets
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from app.game.layout import ACTION_HIGH, ACTION_LOW
from app.game.reward import COMPONENTS
from app.limits import INT32_MAX
from app.play import protocol
from app.play.commands import Actor, Leave, NewMission, Retry, SessionCommand, WatchAI
from app.play.config import PlayConfig
from app.play.mission_card import mission_card
from app.play.protocol import Input
from app.play.recorder import EpisodeRecorder
from app.play.step_writer import StepWriter

log = logging.getLogger("navcoach.server.sessions")

STORAGE_DELAYED = (
    "storage_delayed",
    "The database is not taking writes right now: your steps are queued and will "
    "be stored when it is back. Keep playing.",
)
STORAGE_CAUGHT_UP = ("storage_ok", "Your queued steps are stored.")


class SceneView(Protocol):
    """What a session needs from a viewer (one per connected viser client)."""

    def update(self, state: dict) -> None: ...

    def reset(self, state: dict) -> None: ...


@dataclass(frozen=True)
class PlayerInfo:
    id: int
    name: str


@dataclass
class Mission:
    """One drive from start to goal; it may span several stored episodes when the AI and
    the player hand over the wheel (each stored episode has a single source)."""

    id: str
    seed: int
    steps: int = 0
    total_return: float = 0.0
    outcome: str | None = None
    recorders: list[EpisodeRecorder] = field(default_factory=list)
    """The stored episodes of this mission, in order (the card adds up their terms)."""


@dataclass(frozen=True)
class PlannedStep:
    """A step a session wants taken: the action, the input it came from (None when the AI
    drives) and the monotonic time it fell due."""

    action: np.ndarray
    applied: Input | None
    due: float


class GameSession:
    """One player's world. Every method except ``on_input``/``command``/``attach_view``/
    ``detach_view`` runs on the tick thread."""

    def __init__(
        self,
        *,
        env,
        player: PlayerInfo,
        driver: str,
        send: Callable[[str], None],
        writer: StepWriter,
        sim_version: str,
        config: PlayConfig,
        rng: np.random.Generator,
        driver_meta: dict | None = None,
    ) -> None:
        self.id = secrets.token_urlsafe(16)
        self.env = env
        self.world = env.world_name
        self.player = player
        self.driver = driver
        self.driver_meta = driver_meta or {}
        """What the driver said of itself at the join (a crowd player's persona): kept in the
        meta of each episode it drives."""
        self.send = send
        self._writer = writer
        self._sim_version = sim_version
        self._config = config
        self._rng = rng
        self._dt = float(env.config.control_dt)
        self._max_steps = int(env.config.max_steps)
        self.static_scene: dict = env.scene_static()
        self.scene_state: dict = {}
        self._views: list[SceneView] = []
        self._views_lock = threading.Lock()
        self._commands: deque[SessionCommand] = deque()
        self._input: Input | None = None
        self._input_at = -math.inf
        self._heard_at = time.monotonic()
        self._actor: Actor | None = None
        self._actor_since = math.inf
        self._next_due = -math.inf
        self._paused = True
        """No step was due at the last tick for want of input (the schedule waits with it)."""
        self._recorder: EpisodeRecorder | None = None
        self.mission: Mission | None = None
        self.obs: np.ndarray | None = None
        self.closed = False
        self._storage_delayed = False

    # -- called from the websocket handler (event-loop thread) ------------------------------
    def heard(self) -> None:
        """Any message from the player: the seat is in use."""
        self._heard_at = time.monotonic()

    def on_input(self, message: Input) -> None:
        self._input_at = self._heard_at = time.monotonic()
        self._input = message

    def stop_driving(self) -> None:
        """Every key released: no further step until the next input."""
        self._input = None

    def command(self, command: SessionCommand) -> None:
        self._commands.append(command)

    def attach_view(self, view: SceneView) -> None:
        with self._views_lock:
            self._views.append(view)
        if self.scene_state:
            view.reset(self.scene_state)

    def detach_view(self, view: SceneView) -> None:
        with self._views_lock:
            if view in self._views:
                self._views.remove(view)

    # -- tick thread ----------------------------------------------------------------------
    @property
    def mode(self) -> str:
        """The source of the next step: ``agent`` while the AI drives, else the driver."""
        return "agent" if self._actor is not None else self.driver

    def plan(self, now: float) -> PlannedStep | None:
        """Run queued commands; return the step to take now, if one is due (tick thread)."""
        while self._commands:
            self._run_command(self._commands.popleft(), now)
        if self.closed:
            return None
        if self._actor is None and now - self._heard_at > self._config.idle_release_s:
            minutes = self._config.idle_release_s / 60
            self.emit(
                protocol.error(
                    "idle",
                    f"Closed after {minutes:g} minutes without input to free the "
                    "seat for others; reload the page to play again.",
                )
            )
            self._close()
            return None
        if self.mission is None or self.mission.outcome is not None:
            return None
        if self._actor is not None and self._input_at > self._actor_since:
            self._switch_driver(None, "you have the wheel", now)
        applied = self._input  # read once: the websocket thread may clear it meanwhile
        if self._actor is None and (
            applied is None or now - self._input_at > self._config.input_timeout_s
        ):
            self._paused = True
            return None
        if self._paused:
            # a key pressed again starts on a slot of its own, taken now (not at the last idle
            # tick, which a busy tick loop can leave far behind): no catch-up burst on the
            # slots nobody held a key for, and never sooner than the last step's next slot
            self._next_due = max(self._next_due, now)
            self._paused = False
        if now - self._next_due > self._config.max_lag_steps * self._dt:
            self._next_due = now
        if now < self._next_due:
            return None
        due = self._next_due
        self._next_due += self._dt
        if self._actor is not None:
            assert self.obs is not None
            raw, applied = self._actor.act(self.obs), None
        else:
            raw = (applied.v, applied.w)
        action = np.clip(np.asarray(raw, dtype=np.float32), ACTION_LOW, ACTION_HIGH)
        return PlannedStep(action, applied, due)

    def _run_command(self, command: SessionCommand, now: float) -> None:
        match command:
            case NewMission():
                self._end_recording("aborted")
                self._new_mission()
            case Retry() if self.mission is not None:
                self._end_recording("aborted")
                self._new_mission(self.mission.seed)
            case WatchAI(actor, notice):
                if self.mission is not None and self.mission.outcome is not None:
                    self._new_mission(self.mission.seed)  # the AI drives the mission just played
                self._switch_driver(actor, notice, now)
            case Leave():
                self._close()

    def _switch_driver(self, actor: Actor | None, notice: str, now: float) -> None:
        """Hand the wheel over; the running stored episode ends (aborted) and the mission
        continues in a new one with the new source, so every step carries who drove it."""
        self._end_recording("aborted")
        self._actor = actor
        self._actor_since = math.inf if actor is None else now
        self._input = None if actor is not None else self._input
        self._recorder = self._make_recorder()
        self.emit(protocol.notice(self.mode, notice))

    def _make_recorder(self) -> EpisodeRecorder:
        mission = self.mission
        assert mission is not None
        meta = {"mission": mission.id, "start_step": mission.steps, "takeover": mission.steps > 0}
        if self._actor is None:
            meta.update(self.driver_meta)
        recorder = EpisodeRecorder(
            self._writer,
            source=self.mode,
            world=self.world,
            seed=mission.seed,
            sim_version=self._sim_version,
            player_id=self.player.id,
            meta=meta,
            flush_every=self._config.flush_every_steps,
        )
        mission.recorders.append(recorder)
        return recorder

    def _new_mission(self, seed: int | None = None) -> None:
        """Start a mission: a fresh random one, or the one of ``seed`` again."""
        seed = int(self._rng.integers(INT32_MAX)) if seed is None else seed
        self.obs, info = self.env.reset(seed=seed)
        self.mission = Mission(id=uuid.uuid4().hex, seed=seed)
        self._actor = None
        self._actor_since = math.inf
        self._input = None
        self._recorder = self._make_recorder()
        self.scene_state = self.env.scene_state()
        for view in self._views_snapshot():
            view.reset(self.scene_state)
        self.emit(
            protocol.mission(
                seed=seed,
                world=self.world,
                info=info,
                obs=self.obs,
                max_steps=self._max_steps,
                dt=self._dt,
                mode=self.mode,
            )
        )

    def apply(self, planned: PlannedStep, result: tuple, scene_state: dict, now: float) -> None:
        """Score, store, draw and report a step the env has taken (tick thread)."""
        mission, recorder, obs = self.mission, self._recorder, self.obs
        assert mission is not None and recorder is not None and obs is not None
        action, applied = planned.action, planned.applied
        next_obs, reward, terminated, truncated, info = result
        terms = info["reward_components"]
        recorder.add(
            obs,
            action,
            float(reward),
            next_obs,
            bool(terminated),
            bool(truncated),
            info["pose"],
            [terms[name] for name in COMPONENTS],
        )
        self._tell_storage_state()
        self.obs = next_obs
        mission.steps += 1
        mission.total_return += float(reward)
        self.scene_state = scene_state
        for view in self._views_snapshot():
            view.update(self.scene_state)
        self.emit(
            protocol.state(
                step=mission.steps,
                obs=next_obs,
                reward=reward,
                info=info,
                total_return=mission.total_return,
                steps_left=self._max_steps - mission.steps,
                dt=self._dt,
                mode=self.mode,
                applied=applied,
                due=time.time() - (time.monotonic() - planned.due),
            )
        )
        outcome = info["outcome"]  # set by the env on the step that ends the episode
        if outcome is not None:
            mission.outcome = outcome
            self._actor = None
            self._end_recording(outcome)

    def _tell_storage_state(self) -> None:
        """Tell the player once when the writer falls behind (their steps wait in its queue)
        and once when it has caught up; the game goes on either way."""
        delayed = self._writer.delayed()
        if delayed == self._storage_delayed:
            return
        self._storage_delayed = delayed
        code, message = STORAGE_DELAYED if delayed else STORAGE_CAUGHT_UP
        self.emit(protocol.notice(self.mode, message, code))

    def _end_recording(self, outcome: str) -> None:
        recorder, self._recorder = self._recorder, None
        if recorder is None or not recorder.started or recorder.finished:
            return
        mission = self.mission
        report = outcome != "aborted"

        def announce(summary: Any) -> None:
            if report and mission is not None:
                self.emit(self._result_message(mission, summary, recorder.source))

        recorder.finish(outcome, then=announce)

    def _result_message(self, mission: Mission, summary: Any, source: str) -> dict:
        """Built on the writer thread once the episode is stored, so the rank is current
        (every earlier episode of the mission is stored by then too)."""
        return mission_card(
            self._writer.pool,
            mission=mission,
            summary=summary,
            source=source,
            episode_ids=[r.episode_id() for r in mission.recorders if r.started],
            player_id=self.player.id,
            world=self.world,
        )

    def _close(self) -> None:
        self._end_recording("aborted")
        self.closed = True
        with self._views_lock:
            self._views.clear()
        self.env.close()

    def _views_snapshot(self) -> list[SceneView]:
        with self._views_lock:
            return list(self._views)

    def emit(self, message: dict) -> None:
        try:
            self.send(protocol.encode(message))
        except Exception:  # a vanished client must not stop the tick thread
            log.debug("dropping a message for a closed session %s", self.id)
