"""The pybullet side of the world: one DIRECT client per simulator, stepped only on demand.

Physics never runs between control steps. The world is built once per simulator and saved
in memory (``saveState``); every episode restores that snapshot, contact caches included,
before the robot is placed, so nothing survives from one episode to the next: a seed and a
sequence of actions give the same trajectory bit for bit, whatever ran before. Restoring
costs microseconds where rebuilding the world costs about ten milliseconds.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import pybullet
from pybullet_utils.bullet_client import BulletClient

from app.game.config import ConfigError, EnvConfig
from app.game.laser import Laser
from app.game.robot_urdf import ROBOT_URDF
from app.game.worlds import Obstacle, World

WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")
GRAVITY = -9.81
URDF_MATCH_TOLERANCE = 1e-6
"""How closely robot.urdf's wheel geometry must match RobotConfig (m)."""


@dataclass
class StepTimes:
    """Seconds spent in pybullet stepping and in the laser, summed since the last reset."""

    physics: float = 0.0
    laser: float = 0.0

    def clear(self) -> None:
        self.physics = self.laser = 0.0


class Simulator:
    """A world, a robot and a laser in their own pybullet client."""

    def __init__(self, world: World, config: EnvConfig) -> None:
        self.world = world
        self.config = config
        self.laser = Laser(config.laser)
        self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self.times = StepTimes()
        self.robot = -1
        self._snapshot: int | None = None
        self._com_offset = (0.0, 0.0, 0.0)
        self.start = (0.0, 0.0, 0.0)
        """The exact pose the robot was built at (a replay needs it bit for bit)."""
        self.solid_ids: frozenset[int] = frozenset()
        half_sep = config.robot.wheel_separation / 2
        self._wheel_factor = (1.0 / config.robot.wheel_radius, half_sep / config.robot.wheel_radius)
        self._torques = [config.robot.wheel_max_torque] * len(WHEEL_JOINTS)

    def build(self, start: tuple[float, float, float]) -> None:
        """Restore the pristine world and place the robot at rest at ``start`` (x, y, yaw)."""
        c = self.client
        if self._snapshot is None:
            self._construct()
        c.restoreState(stateId=self._snapshot)
        self.start = start
        x, y, yaw = start
        ox, oy, oz = self._com_offset
        cos, sin = math.cos(yaw), math.sin(yaw)
        c.resetBasePositionAndOrientation(
            self.robot,
            [x + cos * ox - sin * oy, y + sin * ox + cos * oy, oz],
            c.getQuaternionFromEuler([0, 0, yaw]),
        )
        # Velocity motors are on by default in pybullet; zero them so the robot starts still.
        self.drive(0.0, 0.0)
        self.times.clear()

    def _construct(self) -> None:
        """Create the ground, the solids and the robot once, and save that snapshot."""
        c = self.client
        c.resetSimulation()
        c.setGravity(0, 0, GRAVITY)
        c.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / self.config.physics_hz,
            numSolverIterations=self.config.solver_iterations,
            numSubSteps=0,
            deterministicOverlappingPairs=1,
            # Pyramid friction instead of the cone: about 10% cheaper per substep, and on
            # four wheel/caster contacts the difference in traction is negligible.
            enableConeFriction=0,
        )
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        c.createMultiBody(baseMass=0, baseCollisionShapeIndex=plane)
        self.solid_ids = frozenset(self._add_solid(s) for s in self.world.solids)
        # loadURDF places the base link frame; the base pose pybullet reports and resets is
        # that of the centre of mass, so remember the offset between the two.
        self.robot = c.loadURDF(
            str(ROBOT_URDF), basePosition=[0, 0, self.config.robot.wheel_radius]
        )
        self._com_offset = c.getBasePositionAndOrientation(self.robot)[0]
        self.wheels = self._wheel_indices()
        self._snapshot = c.saveState()

    def _add_solid(self, solid: Obstacle) -> int:
        c = self.client
        if solid.shape == "box":
            half = [v / 2 for v in solid.size]  # type: ignore[union-attr]
            shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        elif solid.shape == "cylinder":
            shape = c.createCollisionShape(
                pybullet.GEOM_CYLINDER, radius=solid.radius, height=solid.height
            )
        else:
            shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=solid.radius)
        return c.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=shape,
            basePosition=list(solid.position),
            baseOrientation=c.getQuaternionFromEuler([0, 0, solid.yaw]),
        )

    def _wheel_indices(self) -> list[int]:
        """Find the wheel joints and check robot.urdf against RobotConfig's kinematics."""
        c = self.client
        by_name = {}
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            by_name[info[1].decode()] = (j, info[14])
        wheels = [by_name[name][0] for name in WHEEL_JOINTS]
        separation = abs(by_name[WHEEL_JOINTS[0]][1][1] - by_name[WHEEL_JOINTS[1]][1][1])
        radius = c.getCollisionShapeData(self.robot, wheels[0])[0][3][0]
        robot = self.config.robot
        for field, urdf, configured in (
            ("wheel_separation", separation, robot.wheel_separation),
            ("wheel_radius", radius, robot.wheel_radius),
        ):
            if abs(urdf - configured) > URDF_MATCH_TOLERANCE:
                raise ConfigError(
                    f"robot.{field} is {configured} but {ROBOT_URDF.name} has {urdf:.4f}"
                )
        return wheels

    def wheel_speeds(self, v: float, w: float) -> list[float]:
        """Left and right wheel speeds (rad/s) for body speed ``v`` (m/s) and turn rate ``w``."""
        inv_r, half_sep_over_r = self._wheel_factor
        return [v * inv_r - w * half_sep_over_r, v * inv_r + w * half_sep_over_r]

    def drive(self, v: float, w: float) -> None:
        """Set the wheel velocity motors for a body speed ``v`` (m/s) and turn rate ``w`` (rad/s)."""
        self.client.setJointMotorControlArray(
            self.robot,
            self.wheels,
            pybullet.VELOCITY_CONTROL,
            targetVelocities=self.wheel_speeds(v, w),
            forces=self._torques,
        )

    def advance(self) -> None:
        """Run the physics substeps of one control step."""
        t0 = time.perf_counter()
        step = self.client.stepSimulation
        for _ in range(self.config.substeps):
            step()
        self.times.physics += time.perf_counter() - t0

    def pose(self) -> tuple[float, float, float]:
        """Robot (x, y, yaw) in the ground plane."""
        (x, y, _), (qx, qy, qz, qw) = self.client.getBasePositionAndOrientation(self.robot)
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return x, y, yaw

    def scan(self, pose: tuple[float, float, float]):
        """True laser ranges and hit mask at ``pose`` (see ``Laser.cast``)."""
        t0 = time.perf_counter()
        out = self.laser.cast(self.client, *pose)
        self.times.laser += time.perf_counter() - t0
        return out

    def touching(self) -> bool:
        """Whether the robot body is in contact with an obstacle or wall."""
        solids = self.solid_ids
        return any(p[2] in solids for p in self.client.getContactPoints(bodyA=self.robot))

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None  # type: ignore[assignment]
