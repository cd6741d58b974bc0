"""Malformed, oversized, out-of-range and NaN messages and floods: clamped, dropped or
disconnected, while the server keeps serving everyone else; two players never share a world."""

from __future__ import annotations

import asyncio
import json

import numpy as np
import pytest
import websockets

from app.client.game_client import GameClient, GameRefused, create_player
from app.play import protocol
from app.play.config import PlayConfig
from tests.server.game_server import ended_episodes

GAME = PlayConfig()
"""The server's defaults: what these tests hold the limits to."""


@pytest.mark.parametrize(
    "raw, problem",
    [
        ("{not json", "invalid JSON"),
        ('{"type": "input", "v": NaN, "w": 0}', "non-finite"),
        ('{"type": "input", "v": Infinity, "w": 0}', "non-finite"),
        ('{"type": "input", "v": 1e999, "w": 0}', "finite"),
        ('{"type": "input", "v": "fast", "w": 0}', "'v' must be a number"),
        ('{"type": "input", "v": true, "w": 0}', "'v' must be a number"),
        ('{"type": "input", "w": 0}', "'v' must be a number"),
        ('{"type": "input", "v": 1, "w": 0, "seq": 1.5}', "'seq' must be an integer"),
        ("[1, 2]", "JSON object"),
        ('{"type": "teleport"}', "unknown message type"),
        ('{"type": "join", "token": "", "world": "cluttered"}', "'token'"),
        ('{"type": "join", "token": "t", "world": "cluttered", "driver": "god"}', "'driver'"),
        ('{"type": "join", "token": "t", "world": "cluttered", "persona": "x"}', "'crowd'"),
        (
            '{"type": "join", "token": "t", "world": "w", "driver": "crowd", "persona": "a b"}',
            "'persona' must be letters",
        ),
        ('{"type": "join", "token": "t", "world": "w", "bot_token": 7}', "'bot_token'"),
        (b"\x00\x01", "JSON text frames"),
        ('{"type": "input", "v": 1, "w": 0, "pad": "' + "x" * 600 + '"}', "larger than"),
    ],
)
def test_parse_rejects_malformed_messages(raw, problem):
    with pytest.raises(protocol.ProtocolError, match=problem):
        protocol.parse(raw, GAME)


def test_parse_clamps_out_of_range_values():
    message = protocol.parse('{"type": "input", "v": 7, "w": -3.5, "seq": 4, "t": 1}', GAME)
    assert (message.v, message.w, message.seq) == (1.0, -1.0, 4)
    assert protocol.parse('{"type": "input", "v": -2, "w": 0.25}', GAME).v == 0.0


def test_flood_gate_drops_then_disconnects():
    now = [0.0]
    gate = protocol.FloodGate(GAME, clock=lambda: now[0])
    verdicts = [gate.admit() for _ in range(GAME.flood_disconnect_per_s)]
    assert verdicts[: GAME.flood_limit_per_s] == [True] * GAME.flood_limit_per_s
    assert verdicts[GAME.flood_limit_per_s : -1] == [False] * (
        GAME.flood_disconnect_per_s - GAME.flood_limit_per_s - 1
    )
    assert verdicts[-1] is None
    fresh = protocol.FloodGate(GAME, clock=lambda: now[0])
    for second in range(5):  # a steady 20 per second is fine forever
        now[0] = float(second)
        assert all(fresh.admit() for _ in range(GAME.flood_limit_per_s))


def test_flood_gate_spaces_a_steady_fast_senders_frames_evenly():
    """25 frames a second for 10 s: after the first burst, admitted frames are never further
    apart than two refills, far inside the input timeout (the robot never halts)."""
    now = [0.0]
    gate = protocol.FloodGate(GAME, clock=lambda: now[0])
    admitted = []
    for frame in range(250):
        now[0] = frame * 0.04
        if gate.admit():
            admitted.append(now[0])
    gaps = np.diff(admitted)
    assert gaps.max() <= 2.0 / GAME.flood_limit_per_s + 1e-9 < GAME.input_timeout_s
    assert len(admitted) == pytest.approx(GAME.flood_limit_per_s * 10, abs=GAME.flood_limit_per_s)


async def _joined(base: str, name: str) -> GameClient:
    client = GameClient(base, create_player(base, name)["token"])
    await client.connect()
    return client


def test_bad_messages_are_answered_and_clamped_while_others_play(live):
    base, app = live

    async def go():
        rogue = await _joined(base, "rogue")
        honest = await _joined(base, "honest")
        for raw in ['{"type": "input", "v": NaN, "w": 0}', "{oops", '{"type": "x"}']:
            await rogue.socket.send(raw)
            with pytest.raises(GameRefused, match="bad_message"):
                await rogue.recv()
        await rogue.socket.send(b"\x00binary")
        with pytest.raises(GameRefused, match="bad_message"):
            await rogue.recv()
        await rogue.socket.send(json.dumps({"type": "input", "v": 50, "w": -9, "seq": 1}))
        clamped = await rogue.expect("state")
        assert clamped["ack"] == 1
        states = [await honest.step(1.0, 0.0) for _ in range(3)]
        await rogue.close()
        await honest.close()
        return states

    states = asyncio.run(go())
    assert [s["step"] for s in states] == [1, 2, 3]
    pool = app.state.pool
    ended_episodes(pool, 2)
    actions = np.concatenate([b.actions for b in pool.read_transitions()])
    assert np.abs(actions).max() <= 1.0
    assert [1.0, -1.0] in actions.tolist()


def test_too_many_bad_messages_disconnect(live):
    base, _ = live

    async def go():
        rogue = await _joined(base, "rogue")
        for _ in range(GAME.max_strikes):
            await rogue.socket.send("{bad")
        codes = []
        while not codes or codes[-1] == "bad_message":
            try:
                await rogue.recv(timeout=5)
            except GameRefused as refused:
                codes.append(refused.code)
        return codes

    codes = asyncio.run(go())
    assert codes == ["bad_message"] * (GAME.max_strikes - 1) + ["bad_messages"]


def test_a_flood_is_disconnected_and_the_server_keeps_serving(live):
    base, _ = live

    async def go():
        flooder = await _joined(base, "flooder")
        honest = await _joined(base, "honest")
        for seq in range(GAME.flood_disconnect_per_s + 5):
            try:
                await flooder.send({"type": "input", "v": 1, "w": 0, "seq": seq})
            except websockets.exceptions.ConnectionClosed:
                break
        with pytest.raises(GameRefused) as refused:
            while True:
                await flooder.recv(timeout=5)
        state = await honest.step(0.5, 0.0)
        await honest.close()
        return refused.value.code, state

    code, state = asyncio.run(go())
    assert code == "flood" and state["step"] == 1


def test_oversized_frame_does_not_crash_the_server(live):
    base, _ = live

    async def go():
        rogue = await _joined(base, "big")
        try:
            await rogue.socket.send("x" * (4 * 2**20))  # over uvicorn's frame limit too
            await rogue.recv(timeout=5)
        except (GameRefused, websockets.exceptions.ConnectionClosed):
            pass
        honest = await _joined(base, "after")
        state = await honest.step(1.0, 0.0)
        await honest.close()
        return state

    assert asyncio.run(go())["step"] == 1


def test_two_players_each_drive_only_their_own_robot(live):
    base, app = live

    async def go():
        a = await _joined(base, "alice")
        b = await _joined(base, "bob")
        start_b = b.mission["pose"]
        for _ in range(5):
            await a.step(1.0, 0.0)
        with pytest.raises(TimeoutError):  # bob never gets alice's steps
            await b.expect("state", timeout=0.4)
        state_b = await b.step(0.0, 1.0)
        await a.close()
        await b.close()
        return a, start_b, state_b

    a, start_b, state_b = asyncio.run(go())
    assert a.welcome["session"] != state_b.get("session", None)
    assert state_b["step"] == 1  # bob's world saw one step, not alice's five
    assert np.hypot(state_b["pose"][0] - start_b[0], state_b["pose"][1] - start_b[1]) < 0.05


HUGE = "1" + "0" * 400  # 10**400: beyond float's range
DEEP = "[" * 100_000 + "]" * 100_000
BAD_VALUES = [HUGE, "NaN", "1e999", DEEP]
FIELDS = {
    "input": ({"type": "input", "v": 0.5, "w": 0, "seq": 1, "t": 1}, ("v", "w", "seq", "t")),
    "ping": ({"type": "ping", "t": 1}, ("t",)),
    "any": ({"type": "input", "v": 0.5, "w": 0}, ("type",)),
}


def _with(template: dict, field: str, raw_value: str) -> str:
    text = json.dumps({**template, field: "@@"})
    return text.replace('"@@"', raw_value)


def test_huge_non_finite_and_deep_values_in_every_field_are_bad_messages(live, capfd):
    base, _ = live

    async def go():
        honest = await _joined(base, "honest")
        for template, fields in FIELDS.values():
            for field in fields:
                rogue = await _joined(base, f"rogue-{field}")
                for value in BAD_VALUES:
                    await rogue.socket.send(_with(template, field, value))
                    with pytest.raises(GameRefused, match="bad_message"):
                        await rogue.expect("pong")
                await rogue.close()
        for field in ("token", "world", "driver"):  # the join's own fields: bad_join
            for value in BAD_VALUES:
                socket = await websockets.connect(base.replace("http", "ws") + "/ws/control")
                join = {"type": "join", "token": "t", "world": "cluttered"}
                await socket.send(_with(join, field, value))
                assert json.loads(await socket.recv())["code"] == "bad_join"
                await socket.close()
        state = await honest.step(1.0, 0.0)  # the others were served all along
        await honest.close()
        return state

    assert asyncio.run(go())["type"] == "state"
    log = capfd.readouterr().err
    assert "Traceback" not in log and "Exception in ASGI" not in log


def test_leaving_during_the_join_logs_no_traceback(live, capfd):
    base, _ = live

    async def go():
        for _ in range(5):
            socket = await websockets.connect(base.replace("http", "ws") + "/ws/control")
            await socket.close()
        await asyncio.sleep(0.5)

    asyncio.run(go())
    assert "Traceback" not in capfd.readouterr().err
