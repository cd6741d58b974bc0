"""The game world: robot, laser, worlds as data, reward, the Gymnasium env and the scripted
demonstrator. Knows nothing of HTTP, SQL or torch.

Importing this package registers ``navcoach/Cluttered-v0`` and ``navcoach/Corridor-v0``;
it does not import pybullet (the env module does, when an env is made).
"""

from __future__ import annotations

from importlib.metadata import version

import gymnasium

SIM_REVISION = "navcoach-sim-1"
"""Bump when anything changes what a seed and an action sequence produce."""
SIM_VERSION = f"pybullet-{version('pybullet')}/{SIM_REVISION}"
"""Stored with every episode so that a replay knows which simulator made it."""

ENV_IDS = {"cluttered": "navcoach/Cluttered-v0", "corridor": "navcoach/Corridor-v0"}

for _world, _env_id in ENV_IDS.items():
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, entry_point="app.game.env:NavEnv", kwargs={"world": _world})
