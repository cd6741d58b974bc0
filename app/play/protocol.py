"""The control-websocket protocol: what a game client may send, validated at the boundary.

Client -> server (JSON text frames, at most ``PlayConfig.max_message_bytes``):
  {"type": "join", "token": str, "world": str, "driver": "human" | "scripted" | "crowd",
   "persona": str (crowd only), "bot_token": str (a non-human driver, when the server asks)}
                              first, once
  {"type": "input", "v": 0..1, "w": -1..1, "seq": int, "t": float} drive (values clamped)
  {"type": "stop"}            all keys released: the robot halts at once
  {"type": "new_mission"}     start the next episode after one ended (or abandon this one)
  {"type": "retry"}           the same mission again (same seed)
  {"type": "watch_ai"}        let the latest trained actor drive; any input takes over
  {"type": "ping", "t": float}

Server -> client: "welcome", "mission" (after each reset), "state" (after each step),
"episode_end" (the mission-end card), "camera" (where the page's 3-D view looks, as its
viser client reports it), "notice", "error", "pong". ``state`` carries the observation, so a scripted
client (``navcoach bot``) plays through exactly the path a browser uses.

The replay websocket (``/ws/replay/{episode}``): server -> client "replay" (what is replayed),
then one "frame" per stored step and "replay_end"; client -> server only {"type": "again"}.

Every message is built by a function below, and every close code is a member of ``Close``,
which the pages read as ``/game-assets/protocol.js`` (``close_codes_js``), so neither side
spells a number. (About 400 lines because the wire format is kept whole in this one module,
as the pages see it.)
"""

from __future__ import annotations

import json
import math
import time
from collections import deque
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from app.play.config import PlayConfig

WORLD_NAME_MAX = 64
"""Longest world name a join may carry (world files are named far shorter)."""
MAX_SEQ = 2**53
"""Largest input sequence number: what a browser's numbers hold exactly."""


class ProtocolError(ValueError):
    """A client message is malformed; the message says which field and why."""


@dataclass(frozen=True)
class Join:
    token: str
    world: str
    driver: str = "human"
    """Who sends the inputs: a person, the scripted demonstrator (``navcoach bot``), whose
    steps are stored as ``scripted`` demonstrations, or a synthetic keyboard player
    (``navcoach crowd``), stored as ``crowd`` and never ranked."""
    persona: str | None = None
    """A crowd player's persona (``expert``, ``novice``, ...), kept in each episode's meta."""
    bot_token: str | None = None
    """What a non-human driver shows when the server admits bot drivers only with the
    operator token (``NAVCOACH_BOT_DRIVERS=operator``)."""


@dataclass(frozen=True)
class Input:
    v: float
    w: float
    seq: int
    t: float


@dataclass(frozen=True)
class Command:
    """A message without payload: stop, new_mission, retry, watch_ai."""

    name: str


@dataclass(frozen=True)
class Ping:
    t: float


Message = Join | Input | Command | Ping
COMMANDS = ("stop", "new_mission", "retry", "watch_ai")
DRIVERS = ("human", "scripted", "crowd")
PERSONA_MAX = 32


def _shown(value: object) -> str:
    """A rejected value as a short echo: scalars only (a nested one is named, never
    formatted, so no container of any depth is walked)."""
    if isinstance(value, str | bool | float) or value is None:
        return f"{value!r:.40}"
    if isinstance(value, int):
        return f"{value}" if abs(value) < 10**20 else "a very large integer"
    return f"a JSON {type(value).__name__}"


def _reject_constant(name: str) -> float:
    raise ProtocolError(f"non-finite number {name} is not allowed")


def _number(data: dict, key: str, default: float | None = None) -> float:
    value = data.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ProtocolError(f"field {key!r} must be a number, got {_shown(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond float's range, e.g. 10**400
        raise ProtocolError(f"field {key!r} must be finite, got an integer too large") from None
    if not math.isfinite(value):
        raise ProtocolError(f"field {key!r} must be finite, got {value!r}")
    return value


def _text(data: dict, key: str, limit: int) -> str:
    value = data.get(key)
    if not isinstance(value, str) or not 0 < len(value) <= limit:
        raise ProtocolError(f"field {key!r} must be a string of 1..{limit} characters")
    return value


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def parse(raw: str | bytes | None, config: PlayConfig) -> Message:
    """Decode one client frame; out-of-range numbers are clamped, anything else malformed
    raises ProtocolError (the caller drops the frame and counts a strike)."""
    if not isinstance(raw, str):
        raise ProtocolError("control messages must be JSON text frames")
    if len(raw.encode()) > config.max_message_bytes:
        raise ProtocolError(f"message larger than {config.max_message_bytes} bytes")
    try:
        data = json.loads(raw, parse_constant=_reject_constant)
    except ProtocolError:
        raise
    except json.JSONDecodeError as exc:
        raise ProtocolError(f"invalid JSON: {exc.msg}") from None
    except (ValueError, RecursionError) as exc:  # digits beyond int's limit; deep nesting
        raise ProtocolError(f"invalid JSON: {type(exc).__name__}") from None
    if not isinstance(data, dict):
        raise ProtocolError("a message must be a JSON object")
    kind = data.get("type")
    if kind == "input":
        seq = data.get("seq", 0)
        if isinstance(seq, bool) or not isinstance(seq, int) or abs(seq) > MAX_SEQ:
            raise ProtocolError(f"field 'seq' must be an integer up to 2**53, got {_shown(seq)}")
        return Input(
            v=_clamp(_number(data, "v"), 0.0, 1.0),
            w=_clamp(_number(data, "w"), -1.0, 1.0),
            seq=seq,
            t=_number(data, "t", 0.0),
        )
    if kind in COMMANDS:
        return Command(kind)
    if kind == "ping":
        return Ping(_number(data, "t", 0.0))
    if kind == "join":
        driver = data.get("driver", "human")
        if driver not in DRIVERS:
            raise ProtocolError(f"field 'driver' must be one of {DRIVERS}, got {_shown(driver)}")
        persona = None
        if "persona" in data:
            if driver != "crowd":
                raise ProtocolError("field 'persona' belongs to a 'crowd' driver only")
            persona = _text(data, "persona", PERSONA_MAX)
            if not persona.replace("-", "").replace("_", "").isalnum() or not persona.isascii():
                raise ProtocolError("field 'persona' must be letters, digits, '-' or '_'")
        return Join(
            token=_text(data, "token", 256),
            world=_text(data, "world", WORLD_NAME_MAX),
            driver=driver,
            persona=persona,
            bot_token=_text(data, "bot_token", 256) if "bot_token" in data else None,
        )
    raise ProtocolError(f"unknown message type {_shown(kind)}")


class FloodGate:
    """A connection's message budget. Admitted frames come from a token bucket of
    ``flood_limit_per_s`` (burst and refill per second); frames beyond it are dropped.
    A bucket, not a one-second window: a steady sender above the rate gets its admitted
    frames evenly spaced, where a window admits a burst and then leaves a gap of up to a
    quarter second each second, long enough with a busy server to pass
    ``input_timeout_s`` and halt the robot. At ``flood_disconnect_per_s`` frames of any
    kind in a sliding second the connection is closed."""

    def __init__(self, config: PlayConfig, clock=time.monotonic) -> None:
        self._config = config
        self._clock = clock
        self._all: deque[float] = deque()
        self._tokens = float(config.flood_limit_per_s)
        self._refilled_at = clock()

    def admit(self) -> bool | None:
        """True: handle the frame; False: drop it; None: disconnect the client."""
        now = self._clock()
        while self._all and now - self._all[0] >= 1.0:
            self._all.popleft()
        self._all.append(now)
        if len(self._all) >= self._config.flood_disconnect_per_s:
            return None
        rate = self._config.flood_limit_per_s
        self._tokens = min(rate, self._tokens + (now - self._refilled_at) * rate)
        self._refilled_at = now
        if self._tokens < 1.0:
            return False
        self._tokens -= 1.0
        return True


# -- server -> client ------------------------------------------------------------------------


class Close(IntEnum):
    """Websocket close codes the pages explain to the player (one place for both sides)."""

    POLICY = 1008
    """A bad join, a flood, too many bad messages."""
    FULL = 1013
    """The server holds its most players."""
    BAD_WORLD = 4400
    UNKNOWN_PLAYER = 4401
    """The token names no player: the page sends the visitor to pick a name."""
    UNKNOWN = 4404
    """No such episode (replays) or session (the 3-D view relay)."""
    IDLE = 4408
    NOT_REPLAYABLE = 4409
    """The episode was stored without poses."""
    TOO_MANY_GAMES = 4429


def close_codes_js() -> str:
    """``Close`` as a script the pages load before their own (``CLOSE.UNKNOWN_PLAYER``)."""
    members = ", ".join(f"{code.name}: {code.value}" for code in Close)
    return f"const CLOSE = Object.freeze({{{members}}});\n"


def _floats(values: Any, digits: int = 5) -> list[float]:
    return [round(float(x), digits) for x in np.asarray(values).ravel()]


def welcome(
    *, session: str, player_id: int, player_name: str, world: str, scene: dict, config, standing
) -> dict:
    """The first answer to a join: the session, its 3-D view's path and the input limits;
    ``standing`` is the player's best and rank (``Pool.player_standing``)."""
    return {
        "type": "welcome",
        "session": session,
        "view": f"/play/{session}/",
        "player": {"id": player_id, "name": player_name},
        "world": world,
        "scene": scene,
        "input_timeout_s": config.input_timeout_s,
        "max_rate": config.flood_limit_per_s,
        "rank": standing.rank,
        "best": None if standing.best is None else round(standing.best, 4),
    }


def mission(*, seed: int, world: str, info: dict, obs, max_steps: int, dt: float, mode: str):
    """A mission began (after each reset): where the robot and the goal are."""
    return {
        "type": "mission",
        "seed": seed,
        "world": world,
        "goal": _floats(info["goal"]),
        "pose": _floats(info["pose"]),
        "obs": _floats(obs, 7),
        "max_steps": max_steps,
        "control_dt": dt,
        "mode": mode,
    }


def state(
    *,
    step: int,
    obs,
    reward: float,
    info: dict,
    total_return: float,
    steps_left: int,
    dt: float,
    mode: str,
    applied: Input | None,
    due: float,
) -> dict:
    """One step taken: what the robot sees and scored; ``ack`` names the input it applied
    (None while the AI drives), ``due`` the wall time the step fell due."""
    return {
        "type": "state",
        "step": step,
        "obs": _floats(obs, 7),
        "reward": round(float(reward), 4),
        "components": {k: round(float(v), 4) for k, v in info["reward_components"].items()},
        "return": round(total_return, 4),
        "steps_left": steps_left,
        "time_left": round(steps_left * dt, 2),
        "pose": _floats(info["pose"]),
        "goal_distance": round(float(info["goal_distance"]), 4),
        "min_range": round(float(info["min_range"]), 4),
        "mode": mode,
        "outcome": info["outcome"],
        "ack": None if applied is None else applied.seq,
        "t": None if applied is None else applied.t,
        "due": due,
    }


def episode_end(
    *,
    outcome: str | None,
    total_return: float,
    steps: int,
    seed: int,
    episode_id: int | None,
    episode_ids: list[int],
    source: str,
    terms: dict,
    standing,
) -> dict:
    """The mission-end card (``mission_card``): outcome, return, each reward term's points
    and steps over the mission's stored episodes, and the player's best and rank."""
    return {
        "type": "episode_end",
        "outcome": outcome,
        "return": round(total_return, 4),
        "steps": steps,
        "seed": seed,
        "episode_id": episode_id,
        "episode_ids": episode_ids,
        "source": source,
        "terms": {
            name: {"sum": round(term["sum"], 4), "steps": term["steps"]}
            for name, term in terms.items()
        },
        "rank": standing.rank,
        "best": None if standing.best is None else round(standing.best, 4),
    }


def camera(handle) -> dict:
    """Where the page's 3-D view looks, as its viser client reports it."""
    return {
        "type": "camera",
        "position": [round(float(v), 4) for v in handle.position],
        "look_at": [round(float(v), 4) for v in handle.look_at],
        "up": [round(float(v), 4) for v in handle.up_direction],
        "fov": round(float(handle.fov), 5),
        "aspect": round(float(handle.aspect), 5),
    }


def notice(mode: str, message: str, code: str | None = None) -> dict:
    """Something the HUD says in one line (who drives, storage delayed or caught up)."""
    return {"type": "notice", "mode": mode, "message": message, **({"code": code} if code else {})}


def error(code: str, message: str) -> dict:
    return {"type": "error", "code": code, "message": message}


def pong(t: float) -> dict:
    return {"type": "pong", "t": t}


def encode(message: dict) -> str:
    return json.dumps(message)


# -- the replay socket ------------------------------------------------------------------------
def replay(*, view: str, episode: dict, frames: int, goal, terms, scene: dict) -> dict:
    """The replay page's first message: the episode, its 3-D view's path, the reward terms."""
    return {
        "type": "replay",
        "view": view,
        "episode": episode,
        "frames": frames,
        "goal": list(goal),
        "terms": terms,
        "scene": scene,
    }


def replay_frame(*, index: int, step: int, pose, reward: float, total: float) -> dict:
    """Stored step ``index`` is on screen: its pose, reward and the return so far."""
    return {
        "type": "frame",
        "index": index,
        "step": step,
        "pose": [float(v) for v in pose],
        "reward": float(reward),
        "return": float(total),
    }


def replay_end(frames: int) -> dict:
    return {"type": "replay_end", "frames": frames}


def is_again(text: str | None) -> bool:
    """The replay page asks to watch once more; anything else from it is ignored."""
    try:
        return json.loads(text or "").get("type") == "again"
    except (ValueError, AttributeError):
        return False
