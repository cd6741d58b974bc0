"""Every constant of the world in one place: robot limits, laser, reward and episode timing.

The learner writes ``EnvConfig.to_dict()`` into each run and each model card, and
``EnvConfig.from_dict()`` reads it back, so a saved model always says which world it saw.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any


class ConfigError(ValueError):
    """A configuration value or field is wrong; the message names it."""


class _Section:
    """Shared ``to_dict`` for the config dataclasses (plain JSON-able values)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # type: ignore[call-overload]


@dataclass(frozen=True)
class RobotConfig(_Section):
    """A TurtleBot3 Waffle Pi-like differential drive (public spec; limits from the released code)."""

    v_max: float = 0.26
    """Largest linear speed a command may ask for (m/s)."""
    w_max: float = 1.0
    """Largest angular speed a command may ask for (rad/s); the robot itself allows 1.82."""
    wheel_radius: float = 0.033
    """Must match the wheel collision radius in robot.urdf (checked when the robot loads)."""
    wheel_separation: float = 0.287
    """Distance between the wheel centres; must match robot.urdf."""
    footprint_length: float = 0.281
    """Body extent along the driving direction (m), for drawing and start clearance."""
    footprint_width: float = 0.306
    """Body extent across the driving direction (m)."""
    wheel_max_torque: float = 2.0
    """Torque the wheel velocity motors may use to reach their target (N m)."""

    def __post_init__(self) -> None:
        _positive(self, "v_max", "w_max", "wheel_radius", "wheel_separation")
        _positive(self, "footprint_length", "footprint_width", "wheel_max_torque")


@dataclass(frozen=True)
class LaserConfig(_Section):
    """The 24-beam planar laser of the paper; noise is on for training, off for evaluation."""

    n_beams: int = 24
    fov_min_deg: float = -90.0
    """Angle of beam 0 (the robot's right)."""
    fov_max_deg: float = 90.0
    """Angle of the last beam (the robot's left)."""
    range_min: float = 0.12
    range_max: float = 3.5
    sensor_height: float = 0.17
    """Height of the beams above the ground (m): above the robot body, so rays never hit it."""
    noise: bool = True
    """Add Gaussian range noise (training); switch off for evaluation and tests."""
    noise_sigma: float = 0.01
    """Standard deviation of the range noise (m)."""

    def __post_init__(self) -> None:
        _positive(self, "n_beams", "range_max", "sensor_height")
        if not 0 <= self.range_min < self.range_max:
            raise ConfigError(f"laser.range_min must lie in [0, range_max), got {self.range_min!r}")
        if not self.fov_min_deg < self.fov_max_deg:
            raise ConfigError("laser.fov_min_deg must be smaller than laser.fov_max_deg")
        if self.noise_sigma < 0:
            raise ConfigError(f"laser.noise_sigma must be >= 0, got {self.noise_sigma!r}")


@dataclass(frozen=True)
class RewardConfig(_Section):
    """The paper's equations 2-6: r = r_g + r_c + r_av + r_lv."""

    progress_gain: float = 420.0
    """Reward per metre gained toward the goal in one step."""
    goal_radius: float = 0.5
    """d_gmin: the goal counts as reached closer than this (m); the episode ends."""
    arrival_reward: float = 100.0
    collision_distance: float = 0.25
    """d_romin: nearest obstacle closer than this (m) is a collision; the episode ends."""
    collision_penalty: float = -200.0
    """Paid on collision (laser closer than d_romin, or the body touching an obstacle)."""
    proximity_distance: float = 0.5
    """2 d_romin: between collision_distance and this the proximity penalty applies."""
    proximity_penalty: float = -100.0
    angular_threshold: float = 0.8
    """Fraction of w_max above which turning is penalised."""
    angular_penalty: float = -1.0
    linear_threshold: float = 0.2
    """Fraction of v_max below which driving slowly is penalised."""
    linear_penalty: float = -2.0

    def __post_init__(self) -> None:
        _positive(self, "goal_radius", "collision_distance")
        if self.proximity_distance < self.collision_distance:
            raise ConfigError("reward.proximity_distance must be >= reward.collision_distance")


@dataclass(frozen=True)
class EnvConfig(_Section):
    """One episode's rules: physics timing, length, and the three parts above."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    laser: LaserConfig = field(default_factory=LaserConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    control_dt: float = 0.1
    """Simulated seconds per control step (one action, one laser scan)."""
    physics_hz: int = 240
    """Physics substeps per simulated second; control_dt * physics_hz must be an integer."""
    solver_iterations: int = 10
    """Constraint solver iterations per substep (pybullet's default is 50; 10 is plenty for
    four wheel/caster contacts on flat ground and keeps a control step cheap; the price is a
    creep below 1 mm/s while the robot is commanded to stand still)."""
    max_steps: int = 500
    """Steps after which an episode is truncated (a time limit, never a terminal state)."""
    sample_attempts: int = 2000
    """Rejection-sampling tries for a start/goal pair before reset gives up with an error."""

    def __post_init__(self) -> None:
        _positive(self, "control_dt", "physics_hz", "solver_iterations", "max_steps")
        _positive(self, "sample_attempts")
        substeps = self.control_dt * self.physics_hz
        if abs(substeps - round(substeps)) > 1e-9:
            raise ConfigError(
                f"control_dt * physics_hz must be a whole number of substeps, got {substeps!r}"
            )

    @property
    def substeps(self) -> int:
        return round(self.control_dt * self.physics_hz)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvConfig:
        """Rebuild from ``to_dict()`` output; unknown or mistyped fields raise ConfigError."""
        nested = {"robot": RobotConfig, "laser": LaserConfig, "reward": RewardConfig}
        if not isinstance(data, dict):
            raise ConfigError(f"env config must be a mapping, got {type(data).__name__}")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key in nested:
                kwargs[key] = _build(nested[key], value, key)
            else:
                kwargs[key] = value
        return _build(cls, kwargs, "env", nested=tuple(nested))

    def with_noise(self, noise: bool) -> EnvConfig:
        """The same config with laser noise on (training) or off (evaluation)."""
        return replace(self, laser=replace(self.laser, noise=noise))


def _build(cls: type, data: Any, where: str, nested: tuple[str, ...] = ()) -> Any:
    if not isinstance(data, dict):
        raise ConfigError(f"{where} must be a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    for key, value in data.items():
        if key not in known:
            raise ConfigError(f"{where}.{key} is not a known field (known: {sorted(known)})")
        if key in nested:
            continue
        default = getattr(cls(), key)
        if isinstance(default, bool):
            ok = isinstance(value, bool)
        elif isinstance(default, int):
            ok = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
        if not ok:
            raise ConfigError(f"{where}.{key} must be {type(default).__name__}, got {value!r}")
    return cls(**data)


def _positive(obj: Any, *names: str) -> None:
    section = type(obj).__name__.removesuffix("Config").lower()
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{section}.{name} must be > 0, got {value!r}")
