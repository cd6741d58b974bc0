"""World files: the shipped ones load and sample well; bad ones fail naming the field."""

import json

import numpy as np
import pytest

from app.game.worlds import WorldError, list_worlds, load_world, parse_world
from tests.game.conftest import world_data


def test_shipped_worlds():
    assert {"cluttered", "corridor"} <= set(list_worlds())
    cluttered = load_world("cluttered")
    shapes = [o.shape for o in cluttered.obstacles]
    assert (shapes.count("box"), shapes.count("cylinder"), shapes.count("sphere")) == (13, 8, 1)
    assert cluttered.walls == ()
    corridor = load_world("corridor")
    assert len(corridor.obstacles) == 7 and len(corridor.walls) >= 6


def test_world_module_does_not_import_pybullet():
    import subprocess
    import sys

    code = "import sys, app.game.worlds, app.game; print('pybullet' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("name", ["cluttered", "corridor"])
def test_missions_keep_clearance_and_distance(name):
    world = load_world(name)
    rng = np.random.default_rng(0)
    lo, hi = world.start_goal_distance
    assert hi < 13.0  # an episode allows at most 500 x 0.1 s x 0.26 m/s = 13 m of travel
    for _ in range(200):
        (sx, sy, yaw), (gx, gy) = world.sample_mission(rng, 2000)
        assert world.clearance([[gx, gy]])[0] >= world.goal_clearance
        assert world.clearance([[sx, sy]])[0] >= world.start_clearance
        assert lo <= np.hypot(gx - sx, gy - sy) <= hi
        assert -np.pi <= yaw <= np.pi


def test_load_by_path(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(world_data(name="mine")))
    assert load_world(path).name == "mine"


BOX = {"shape": "box", "size": [1.0, 1.0, 1.0], "position": [-5.0, 0.0]}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"name": None}, "name must be a non-empty string"),
        ({"bounds": {"x": [-10, 10]}}, "bounds.y is missing"),
        ({"obstacles": "none"}, "obstacles must be a list"),
        (
            {"obstacles": [{"shape": "cone", "position": [0, 0]}]},
            r"obstacles\[0\].shape must be one of",
        ),
        ({"obstacles": [{"shape": "box", "position": [1, 2]}]}, r"obstacles\[0\].size is missing"),
        (
            {"obstacles": [{"shape": "sphere", "radius": "big", "position": [1, 2]}]},
            r"obstacles\[0\].radius must be a finite number",
        ),
        (
            {"obstacles": [{"shape": "cylinder", "radius": 0.5, "position": [1, 2]}]},
            r"obstacles\[0\].height is missing",
        ),
        (
            {"walls": [{"size": [1, 1, -1], "position": [3, 3]}]},
            r"walls\[0\].size\[2\] must be > 0",
        ),
        ({"walls": [{"size": [1, 1, 1], "position": [3]}]}, r"walls\[0\].position must be a list"),
        ({"start": {"clearance": 0.3}}, "start.regions is missing"),
        ({"goal": {"regions": [], "clearance": 0.5}}, "goal.regions must be a non-empty list"),
        ({"start_goal_distance": [5.0, 1.0]}, "start_goal_distance must be"),
        ({"obstacles": [BOX]}, r"goal.regions\[0\] is inside or within 0.5 m of an obstacle"),
        (
            {"goal": {"regions": [{"x": [-20, -19], "y": [0, 0]}], "clearance": 0.5}},
            r"goal.regions\[0\] lies outside the bounds",
        ),
        ({"start_goal_distance": [6.0, 9.0]}, "start_goal_distance .* cannot be met"),
        ({"colors": {"roof": "#aabbcc"}}, r"colors.roof is not one of"),
        ({"colors": {"wall": "red"}}, r"colors.wall must be a colour like"),
    ],
)
def test_bad_world_names_the_field(change, message):
    with pytest.raises(WorldError, match=message):
        parse_world(world_data(**change), source="bad.json")


def test_bad_world_file_errors(tmp_path):
    with pytest.raises(WorldError, match="unknown world 'moon'"):
        load_world("moon")
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(WorldError, match="broken.json: not valid JSON"):
        load_world(broken)
    missing = world_data()
    del missing["goal"]
    path = tmp_path / "nogoal.json"
    path.write_text(json.dumps(missing))
    with pytest.raises(WorldError, match="nogoal.json: goal is missing"):
        load_world(path)
    assert issubclass(WorldError, ValueError)


def test_worlds_name_their_colours_and_unnamed_parts_take_the_defaults():
    from app.game.worlds import DEFAULT_COLORS

    cluttered = load_world("cluttered")
    assert (
        cluttered.colors["box"] == "#b07a45" and cluttered.colors["wall"] == DEFAULT_COLORS["wall"]
    )
    assert parse_world(world_data()).colors == DEFAULT_COLORS
