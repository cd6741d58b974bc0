"""The 3-D view: a viser server inside this process, one private scene per game session.

viser listens on loopback only; browsers reach it through ``viser_relay``, which opens the
upstream websocket with the session id in a header. viser has no public way to see a
connection's request, so ``_session_of`` reads it from the websocket viser keeps for each
client (``viser==1.1.1`` is pinned; ``tests/server/test_viser_scene.py`` fails if that moves).
Everything is drawn through ``ClientHandle.scene``, so a player sees only their own robot.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from app.server.game_config import GAME, GameServerConfig

log = logging.getLogger("navcoach.server.viser")

SESSION_HEADER = "X-Navcoach-Session"


@dataclass(frozen=True)
class Palette:
    ground: tuple[int, int, int] = (236, 238, 241)
    obstacle: tuple[int, int, int] = (120, 132, 150)
    wall: tuple[int, int, int] = (90, 98, 112)
    robot: tuple[int, int, int] = (40, 110, 220)
    robot_nose: tuple[int, int, int] = (250, 250, 250)
    goal: tuple[int, int, int] = (225, 30, 30)
    ray_free: tuple[int, int, int] = (60, 190, 90)
    ray_hit: tuple[int, int, int] = (240, 140, 20)


PALETTE = Palette()
ROBOT_HEIGHT = 0.19
RAY_THICKNESS = 0.012
DRAW_IDLE_S = 0.5
"""The drawing thread sleeps this long at most when no view changed."""


def yaw_wxyz(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


class RobotView:
    """One viser client's drawing of one session.

    ``reset``/``update`` come from a tick lane and only note the newest state; the hub's
    drawing thread calls ``draw``. A lane never waits on viser this way (viser's queues take
    locks its own event loop holds while it sends), and a view that falls behind skips
    straight to the newest pose instead of queueing stale ones.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        static: dict,
        mark_dirty: Callable[[RobotView], None],
        config: GameServerConfig = GAME,
    ) -> None:
        self.client = client
        self._config = config
        self._mark_dirty = mark_dirty
        self._lock = threading.Lock()
        self._latest: dict | None = None
        self._goal_changed = False
        self._hits: tuple[bool, ...] = ()
        self._anchor: tuple[float, float, float] | None = None
        scene = client.scene
        scene.set_up_direction("+z")
        self._draw_world(scene, static)
        length, width = (float(v) for v in static["robot"]["footprint"])
        self._robot = scene.add_frame("/robot", show_axes=False)
        scene.add_box(
            "/robot/body",
            color=PALETTE.robot,
            dimensions=(length, width, ROBOT_HEIGHT),
            position=(0.0, 0.0, ROBOT_HEIGHT / 2),
        )
        scene.add_box(
            "/robot/nose",
            color=PALETTE.robot_nose,
            dimensions=(length * 0.25, width * 0.5, 0.02),
            position=(length * 0.35, 0.0, ROBOT_HEIGHT + 0.01),
        )
        self._goal = scene.add_icosphere("/goal", radius=0.25, color=PALETTE.goal)
        self._rays: viser.LineSegmentsHandle | None = None

    def _draw_world(self, scene, static: dict) -> None:
        (x0, x1), (y0, y1) = static["bounds"]["x"], static["bounds"]["y"]
        scene.add_grid(
            "/ground",
            width=float(x1 - x0),
            height=float(y1 - y0),
            position=((x0 + x1) / 2, (y0 + y1) / 2, 0.0),
            plane_color=PALETTE.ground,
            plane_opacity=1.0,
        )
        solids = [(o, PALETTE.obstacle) for o in static["obstacles"]]
        solids += [(w, PALETTE.wall) for w in static["walls"]]
        for index, (solid, color) in enumerate(solids):
            name = f"/world/solid_{index}"
            position = tuple(float(x) for x in solid["position"])
            wxyz = yaw_wxyz(float(solid["yaw"]))
            shape = solid["shape"]
            if shape == "box":
                size = tuple(float(x) for x in solid["size"])
                scene.add_box(name, color=color, dimensions=size, position=position, wxyz=wxyz)
            elif shape == "cylinder":
                scene.add_cylinder(
                    name,
                    radius=float(solid["radius"]),
                    height=float(solid["height"]),
                    color=color,
                    position=position,
                    wxyz=wxyz,
                )
            elif shape == "sphere":
                scene.add_icosphere(
                    name, radius=float(solid["radius"]), color=color, position=position
                )

    def reset(self, state: dict) -> None:
        with self._lock:
            self._latest, self._goal_changed = state, True
        self._mark_dirty(self)

    def update(self, state: dict) -> None:
        with self._lock:
            self._latest = state
        self._mark_dirty(self)

    def draw(self) -> None:
        with self._lock:
            state, goal_changed = self._latest, self._goal_changed
            self._goal_changed = False
        if state is None:
            return
        if goal_changed:
            goal = state["goal"]
            self._goal.radius = float(state["goal_radius"])
            self._goal.position = (float(goal[0]), float(goal[1]), 0.25)
        x, y, yaw = (float(v) for v in state["pose"])
        rays = state["rays"]
        points = np.stack(
            [np.asarray(rays["origin"], np.float32), np.asarray(rays["end"], np.float32)], axis=1
        )
        hits = tuple(rays["hit"])
        with self.client.atomic():
            self._robot.position = (x, y, 0.0)
            self._robot.wxyz = yaw_wxyz(yaw)
            if self._rays is None:
                self._rays = self.client.scene.add_line_segments(
                    "/rays", points=points, colors=self._colors(hits), thickness=RAY_THICKNESS
                )
            else:
                self._rays.points = points
                if hits != self._hits:
                    self._rays.colors = self._colors(hits)
            self._hits = hits
            self._follow(x, y, yaw, force=goal_changed)

    @staticmethod
    def _colors(hits: tuple[bool, ...]) -> np.ndarray:
        return np.where(
            np.asarray(hits, bool)[:, None, None],
            np.asarray(PALETTE.ray_hit, np.uint8),
            np.asarray(PALETTE.ray_free, np.uint8),
        ).repeat(2, axis=1)

    def _follow(self, x: float, y: float, yaw: float, force: bool) -> None:
        """Move the camera behind the robot once it has gone far enough from where the
        camera last looked (a camera update costs viser about three times a pose update)."""
        config = self._config
        if not force and self._anchor is not None:
            ax, ay, ayaw = self._anchor
            turned = abs(math.remainder(yaw - ayaw, math.tau))
            if math.hypot(x - ax, y - ay) < config.camera_refollow_m and (
                turned < config.camera_refollow_rad
            ):
                return
        self._anchor = (x, y, yaw)
        camera = self.client.camera
        camera.look_at = (x, y, 0.0)
        camera.position = (
            x - config.camera_distance * math.cos(yaw),
            y - config.camera_distance * math.sin(yaw),
            config.camera_height,
        )


class ViserHub:
    """Owns the loopback viser server and binds each of its clients to a game session."""

    def __init__(self, lookup: Callable[[str], object | None]) -> None:
        self._lookup = lookup
        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.server.gui.configure_theme(show_logo=False, show_share_button=False)
        self.server.gui.main_panel.minimize()  # the game page has its own HUD
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(self._disconnect)
        self._views: dict[int, tuple[object, RobotView]] = {}
        self._lock = threading.Lock()
        self._dirty: dict[int, RobotView] = {}
        self._wake = threading.Event()
        self._stopped = threading.Event()
        self._drawer = threading.Thread(target=self._draw_loop, name="navcoach-views", daemon=True)
        self._drawer.start()

    def _mark_dirty(self, view: RobotView) -> None:
        with self._lock:
            self._dirty[id(view)] = view
        self._wake.set()

    def _draw_loop(self) -> None:
        while not self._stopped.is_set():
            self._wake.wait(timeout=DRAW_IDLE_S)
            self._wake.clear()
            with self._lock:
                dirty, self._dirty = list(self._dirty.values()), {}
            for view in dirty:
                try:
                    view.draw()
                except Exception:  # a client that vanished mid-draw
                    log.debug("drawing a view failed", exc_info=True)

    @property
    def upstream_url(self) -> str:
        return f"ws://127.0.0.1:{self.server.get_port()}"

    @property
    def subprotocol(self) -> str:
        return f"viser-v{viser.__version__}"

    def _session_of(self, client: viser.ClientHandle) -> str | None:
        connection = self.server._websock_server._live_connections.get(client.client_id)
        if connection is None or connection.request is None:
            return None
        return connection.request.headers.get(SESSION_HEADER)

    def _connect(self, client: viser.ClientHandle) -> None:
        session = self._lookup(self._session_of(client) or "")
        if session is None:
            log.warning("viser client %s has no game session; ignoring it", client.client_id)
            return
        view = RobotView(client, session.static_scene, self._mark_dirty)
        with self._lock:
            self._views[client.client_id] = (session, view)
        session.attach_view(view)

    def _disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            entry = self._views.pop(client.client_id, None)
        if entry is not None:
            session, view = entry
            session.detach_view(view)

    def stop(self) -> None:
        self._stopped.set()
        self._wake.set()
        self._drawer.join(timeout=5)
        self.server.stop()
