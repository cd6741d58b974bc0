"""Worlds as data: one JSON file per world, validated on load, with mission sampling.

A world file gives the static obstacles and walls, the bounds, the regions where starts and
goals are drawn, how far from any obstacle each must be, and how far apart they must lie.
Adding a world means adding a file to ``app/game/worlds/``. This module must not import
pybullet: the storage layer imports it to check world names.

File format (metres, radians; every field is checked and an error names the bad one)::

    name                 non-empty string
    description          optional string
    bounds               {"x": [lo, hi], "y": [lo, hi]}: the drawable area; regions lie inside
    obstacles            [{"shape": "box", "size": [lx, ly, lz], "position": [x, y(, z)],
                           "yaw": r} | {"shape": "cylinder", "radius", "height", "position"}
                          | {"shape": "sphere", "radius", "position"}]; z defaults to resting
                          on the ground; all static (mass 0)
    walls                [{"size": [lx, ly, lz], "position": [x, y(, z)], "yaw": r}]: boxes
    start                {"regions": [{"x": [lo, hi], "y": [lo, hi]}, ...],
                          "yaw": [lo, hi] (default [-pi, pi]), "clearance": m}
    goal                 {"regions": [...], "clearance": m}: goals keep this far from solids
    start_goal_distance  [min, max] straight-line distance between start and goal
    colors               optional {"ground" | "wall" | "box" | "cylinder" | "sphere": "#rrggbb"}:
                          how the game draws the world (missing keys take DEFAULT_COLORS)
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

WORLD_DIR = Path(__file__).with_name("worlds")
SHAPES = ("box", "cylinder", "sphere")
GRID_STEP = 0.25
"""Spacing (m) of the grid used to prove on load that every region has usable points."""
SAMPLE_BATCH = 64
"""Candidate starts and goals drawn per rejection-sampling round."""
DEFAULT_COLORS = {
    "ground": "#eceef1",
    "wall": "#5a6270",
    "box": "#78849a",
    "cylinder": "#78849a",
    "sphere": "#78849a",
}
"""Drawing colours of a world file that names none."""
HEX_COLOR = re.compile(r"#[0-9a-fA-F]{6}")


class WorldError(ValueError):
    """A world file is missing, malformed or unusable; the message names the field."""


@dataclass(frozen=True)
class Obstacle:
    """A static, fixed (mass 0) body: a box, an upright cylinder or a sphere."""

    shape: str
    position: tuple[float, float, float]
    yaw: float = 0.0
    size: tuple[float, float, float] | None = None
    """Full box extents (x, y, z) in metres; boxes only."""
    radius: float | None = None
    height: float | None = None
    """Cylinder height; spheres and boxes leave it None."""

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "shape": self.shape,
            "position": list(self.position),
            "yaw": self.yaw,
        }
        if self.shape == "box":
            out["size"] = list(self.size or ())
        else:
            out["radius"] = self.radius
            if self.shape == "cylinder":
                out["height"] = self.height
        return out


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle in the ground plane."""

    x: tuple[float, float]
    y: tuple[float, float]

    @property
    def area(self) -> float:
        return (self.x[1] - self.x[0]) * (self.y[1] - self.y[0])

    def grid(self, step: float) -> np.ndarray:
        xs = np.arange(self.x[0], self.x[1] + 1e-9, step) if self.x[1] > self.x[0] else [self.x[0]]
        ys = np.arange(self.y[0], self.y[1] + 1e-9, step) if self.y[1] > self.y[0] else [self.y[0]]
        gx, gy = np.meshgrid(xs, ys)
        return np.stack([gx.ravel(), gy.ravel()], axis=1)


@dataclass(frozen=True)
class World:
    """A validated world: obstacles, walls, bounds and mission sampling rules."""

    name: str
    description: str
    bounds: Region
    obstacles: tuple[Obstacle, ...]
    walls: tuple[Obstacle, ...]
    start_regions: tuple[Region, ...]
    start_yaw: tuple[float, float]
    start_clearance: float
    goal_regions: tuple[Region, ...]
    goal_clearance: float
    start_goal_distance: tuple[float, float]
    colors: dict[str, str]
    """Drawing colours by part (see ``DEFAULT_COLORS``); physics ignores them."""

    @property
    def solids(self) -> tuple[Obstacle, ...]:
        """Everything the robot can hit: obstacles and walls."""
        return self.obstacles + self.walls

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Ground-plane distance (m) from each point (N, 2) to the nearest solid; <= 0 inside."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        best = np.full(len(points), np.inf)
        for solid in self.solids:
            best = np.minimum(best, _footprint_distance(solid, points))
        return best

    def sample_mission(
        self, rng: np.random.Generator, attempts: int
    ) -> tuple[tuple[float, float, float], tuple[float, float]]:
        """Draw (start x, y, yaw) and goal (x, y) obeying clearances and distance limits."""
        lo, hi = self.start_goal_distance
        for _ in range(max(1, attempts // SAMPLE_BATCH)):
            starts = _sample_points(self.start_regions, rng, SAMPLE_BATCH)
            goals = _sample_points(self.goal_regions, rng, SAMPLE_BATCH)
            dist = np.linalg.norm(starts - goals, axis=1)
            ok = (
                (self.clearance(starts) >= self.start_clearance)
                & (self.clearance(goals) >= self.goal_clearance)
                & (dist >= lo)
                & (dist <= hi)
            )
            if ok.any():
                i = int(np.argmax(ok))
                yaw = float(rng.uniform(*self.start_yaw))
                return (float(starts[i, 0]), float(starts[i, 1]), yaw), (
                    float(goals[i, 0]),
                    float(goals[i, 1]),
                )
        raise WorldError(
            f"world {self.name!r}: no start/goal pair found in {attempts} attempts; "
            "widen the regions or relax start_goal_distance"
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data for drawing the world (JSON-able)."""
        return {
            "name": self.name,
            "description": self.description,
            "bounds": {"x": list(self.bounds.x), "y": list(self.bounds.y)},
            "obstacles": [o.to_dict() for o in self.obstacles],
            "walls": [w.to_dict() for w in self.walls],
            "start_regions": [{"x": list(r.x), "y": list(r.y)} for r in self.start_regions],
            "goal_regions": [{"x": list(r.x), "y": list(r.y)} for r in self.goal_regions],
            "colors": dict(self.colors),
        }


def list_worlds() -> list[str]:
    """Names of the worlds shipped with the game (one JSON file each)."""
    return sorted(p.stem for p in WORLD_DIR.glob("*.json"))


def load_world(name_or_path: str | Path) -> World:
    """Load and validate a world by name (``cluttered``) or by path to a JSON file."""
    path = Path(name_or_path)
    if path.suffix != ".json":
        if str(name_or_path) not in list_worlds():
            raise WorldError(f"unknown world {str(name_or_path)!r}; known: {list_worlds()}")
        path = WORLD_DIR / f"{name_or_path}.json"
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise WorldError(f"cannot read world file {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise WorldError(f"{path.name}: not valid JSON ({exc})") from None
    return parse_world(data, source=path.name)


def parse_world(data: Any, source: str = "world") -> World:
    """Validate a world given as plain data; every error names ``source`` and the field."""
    p = _Fields(source)
    root = p.mapping(data, "")
    name = p.string(root, "name")
    bounds = p.region(p.get(root, "bounds"), "bounds")
    obstacles = tuple(
        p.obstacle(o, f"obstacles[{i}]") for i, o in enumerate(p.array(root, "obstacles"))
    )
    walls = tuple(
        p.obstacle({"shape": "box", **p.mapping(w, f"walls[{i}]")}, f"walls[{i}]")
        for i, w in enumerate(p.array(root, "walls"))
    )
    start = p.mapping(p.get(root, "start"), "start")
    goal = p.mapping(p.get(root, "goal"), "goal")
    start_yaw = p.interval(start.get("yaw", [-math.pi, math.pi]), "start.yaw")
    distance = p.interval(p.get(root, "start_goal_distance"), "start_goal_distance")
    world = World(
        name=name,
        description=str(root.get("description", "")),
        bounds=bounds,
        obstacles=obstacles,
        walls=walls,
        start_regions=p.regions(start, "start"),
        start_yaw=start_yaw,
        start_clearance=p.number(start, "clearance", "start.", minimum=0.0),
        goal_regions=p.regions(goal, "goal"),
        goal_clearance=p.number(goal, "clearance", "goal.", minimum=0.0),
        start_goal_distance=distance,
        colors=p.colors(root.get("colors", {})),
    )
    _check_usable(world, source)
    return world


def _check_usable(world: World, source: str) -> None:
    """Prove on load that starts and goals exist and that some pair meets the distance rule."""
    usable = {}
    for kind, regions, clearance in (
        ("start", world.start_regions, world.start_clearance),
        ("goal", world.goal_regions, world.goal_clearance),
    ):
        kept = []
        for i, region in enumerate(regions):
            if not (
                world.bounds.x[0] <= region.x[0]
                and region.x[1] <= world.bounds.x[1]
                and world.bounds.y[0] <= region.y[0]
                and region.y[1] <= world.bounds.y[1]
            ):
                raise WorldError(f"{source}: {kind}.regions[{i}] lies outside the bounds")
            pts = region.grid(GRID_STEP)
            pts = pts[world.clearance(pts) >= clearance]
            if len(pts) == 0:
                raise WorldError(
                    f"{source}: {kind}.regions[{i}] is inside or within {clearance} m of "
                    "an obstacle everywhere"
                )
            kept.append(pts)
        usable[kind] = np.concatenate(kept)
    starts, goals = usable["start"], usable["goal"]
    lo, hi = world.start_goal_distance
    d = np.linalg.norm(starts[:, None, :] - goals[None, ::4, :], axis=2)
    if not ((d >= lo) & (d <= hi)).any():
        raise WorldError(
            f"{source}: start_goal_distance {list(world.start_goal_distance)} cannot be met "
            "by any start and goal in the regions"
        )


def _footprint_distance(solid: Obstacle, points: np.ndarray) -> np.ndarray:
    centre = np.asarray(solid.position[:2])
    rel = points - centre
    if solid.shape == "box":
        c, s = math.cos(solid.yaw), math.sin(solid.yaw)
        local = np.abs(rel @ np.array([[c, -s], [s, c]]))
        half = np.asarray(solid.size[:2]) / 2  # type: ignore[index]
        outside = np.linalg.norm(np.maximum(local - half, 0.0), axis=1)
        inside = np.minimum(np.max(local - half, axis=1), 0.0)
        return outside + inside
    return np.linalg.norm(rel, axis=1) - float(solid.radius)  # type: ignore[arg-type]


def _sample_points(regions: tuple[Region, ...], rng: np.random.Generator, n: int) -> np.ndarray:
    areas = np.array([max(r.area, 1e-9) for r in regions])
    which = rng.choice(len(regions), size=n, p=areas / areas.sum())
    lo = np.array([[r.x[0], r.y[0]] for r in regions])[which]
    hi = np.array([[r.x[1], r.y[1]] for r in regions])[which]
    return lo + rng.random((n, 2)) * (hi - lo)


class _Fields:
    """Typed field readers whose errors say which file and which field is wrong."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, problem: str) -> WorldError:
        return WorldError(f"{self.source}: {field} {problem}")

    def get(self, obj: dict, key: str, prefix: str = "") -> Any:
        if key not in obj:
            raise self.fail(prefix + key, "is missing")
        return obj[key]

    def mapping(self, value: Any, field: str) -> dict:
        if not isinstance(value, dict):
            raise self.fail(field or "top level", f"must be an object, got {_kind(value)}")
        return value

    def array(self, obj: dict, key: str) -> list:
        value = self.get(obj, key)
        if not isinstance(value, list):
            raise self.fail(key, f"must be a list, got {_kind(value)}")
        return value

    def string(self, obj: dict, key: str) -> str:
        value = self.get(obj, key)
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def number(self, obj: dict, key: str, prefix: str = "", minimum: float | None = None) -> float:
        value = self.get(obj, key, prefix)
        return self.check_number(value, prefix + key, minimum)

    def check_number(self, value: Any, field: str, minimum: float | None = None) -> float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise self.fail(field, f"must be a finite number, got {value!r}")
        if minimum is not None and value < minimum:
            raise self.fail(field, f"must be >= {minimum}, got {value!r}")
        return float(value)

    def vector(self, value: Any, field: str, lengths: tuple[int, ...]) -> tuple[float, ...]:
        if not isinstance(value, list) or len(value) not in lengths:
            raise self.fail(field, f"must be a list of {' or '.join(map(str, lengths))} numbers")
        return tuple(self.check_number(v, f"{field}[{i}]") for i, v in enumerate(value))

    def interval(self, value: Any, field: str) -> tuple[float, float]:
        lo, hi = self.vector(value, field, (2,))
        if lo > hi:
            raise self.fail(field, f"must be [low, high] with low <= high, got {value!r}")
        return lo, hi

    def region(self, value: Any, field: str) -> Region:
        obj = self.mapping(value, field)
        return Region(
            x=self.interval(self.get(obj, "x", field + "."), field + ".x"),
            y=self.interval(self.get(obj, "y", field + "."), field + ".y"),
        )

    def regions(self, obj: dict, prefix: str) -> tuple[Region, ...]:
        items = self.get(obj, "regions", prefix + ".")
        if not isinstance(items, list) or not items:
            raise self.fail(prefix + ".regions", "must be a non-empty list of regions")
        return tuple(self.region(r, f"{prefix}.regions[{i}]") for i, r in enumerate(items))

    def colors(self, value: Any) -> dict[str, str]:
        given = self.mapping(value, "colors")
        for key, color in given.items():
            if key not in DEFAULT_COLORS:
                raise self.fail(f"colors.{key}", f"is not one of {list(DEFAULT_COLORS)}")
            if not isinstance(color, str) or not HEX_COLOR.fullmatch(color):
                raise self.fail(f"colors.{key}", f"must be a colour like '#a0b1c2', got {color!r}")
        return {**DEFAULT_COLORS, **given}

    def obstacle(self, value: Any, field: str) -> Obstacle:
        obj = self.mapping(value, field)
        shape = self.get(obj, "shape", field + ".")
        if shape not in SHAPES:
            raise self.fail(field + ".shape", f"must be one of {list(SHAPES)}, got {shape!r}")
        xyz = self.vector(self.get(obj, "position", field + "."), field + ".position", (2, 3))
        yaw = self.check_number(obj.get("yaw", 0.0), field + ".yaw")
        size = radius = height = None
        if shape == "box":
            size = self.vector(self.get(obj, "size", field + "."), field + ".size", (3,))
            for i, v in enumerate(size):
                if v <= 0:
                    raise self.fail(f"{field}.size[{i}]", f"must be > 0, got {v!r}")
            rest = size[2] / 2
        else:
            radius = self.number(obj, "radius", field + ".", minimum=1e-3)
            rest = radius
            if shape == "cylinder":
                height = self.number(obj, "height", field + ".", minimum=1e-3)
                rest = height / 2
        position = (xyz[0], xyz[1], xyz[2] if len(xyz) == 3 else rest)
        return Obstacle(shape, position, yaw, size, radius, height)  # type: ignore[arg-type]


def _kind(value: Any) -> str:
    return "null" if value is None else type(value).__name__
