"""The closed loop: PyBullet world + alignment controller + null-space policy, and its record.

Timeline of a run: the arm starts ``standoff`` m off the surface with the tool z axis along
the inward normal (optionally tilted by ``tilt_deg``) and moves in along z_T under the force
task alone; at first contact the circle context is fixed (default: centre at the contact
point, radius the demonstrated one) and π̃ is switched on in the null space.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import SimulationRecord
from lwcpl_cli.errors import SimulationError, UsageError
from lwcpl_cli.geometry import perpendicular_axes
from lwcpl_cli.kinematics import ToolStates
from lwcpl_cli.locally_weighted import WipingContext
from lwcpl_cli.robots import Robot
from lwcpl_cli.sim.controller import AlignmentController, ControllerSpec
from lwcpl_cli.sim.metrics import Metrics, alignment_error_deg, compute_metrics
from lwcpl_cli.sim.policy_adapter import NullSpacePolicy
from lwcpl_cli.sim.surfaces import Surface
from lwcpl_cli.sim.tool import ToolModel, solve_start_pose
from lwcpl_cli.sim.world import SensorSpec, SpongeSpec, World

Array = NDArray[np.float64]
UNSTABLE_FORCE = 20.0  # × the target force: the run is aborted as unstable
Q_HOME = np.array([0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0])  # tool down, 0.62 m in front of the base


@dataclass(frozen=True)
class SimulationConfig:
    """Everything a run needs besides the robot and the policy.

    duration : simulated seconds; dt : physics step, s
    centre : circle centre (3,) world m, or None for the first contact point
    circle_radius : m, or None for the demonstrated radius (``default_radius``)
    standoff : start distance of the tool point from the surface, m
    tilt_deg : start tilt of the tool from the surface normal, degrees
    q_seed : joint configuration the start pose is searched from (n,)
    settle_s : seconds after first contact left out of force and alignment figures
    """

    surface: Surface
    duration: float = 10.0
    dt: float = 1.0 / 240.0
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    centre: Array | None = None
    circle_radius: float | None = None
    default_radius: float = 0.05
    standoff: float = 0.01
    tilt_deg: float = 0.0
    q_seed: Array = field(default_factory=lambda: Q_HOME.copy())
    sponge: SpongeSpec = field(default_factory=SpongeSpec)
    sensor: SensorSpec = field(default_factory=SensorSpec)
    settle_s: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise UsageError(f"expected a positive --duration in seconds, got {self.duration}")
        if not (0 < self.dt <= 0.02):
            raise UsageError(f"expected a physics step in (0, 0.02] s, got {self.dt}")
        if self.circle_radius is not None and not (0 < self.circle_radius < 0.5):
            raise UsageError(f"expected a circle radius in (0, 0.5) m, got {self.circle_radius}")


@dataclass
class SimulationResult:
    """A recorded run. Arrays have K = number of steps rows.

    t (K,) s; q, u (K, n) rad, rad/s; position (K, 3) m; rotation (K, 3, 3) tool axes as
    columns; wrench (K, 6) [f; m] in tool axes, N, Nm; contact (K,) bool; contact_points (K,).
    """

    t: Array
    q: Array
    u: Array
    position: Array
    rotation: Array
    wrench: Array
    contact: NDArray[np.bool_]
    contact_points: NDArray[np.int32]
    surface: Surface
    centre: Array
    radius: float
    first_contact: int
    metrics: Metrics
    config: SimulationConfig
    joint_names: tuple[str, ...] = ()

    @property
    def quaternion(self) -> Array:
        """Tool orientation as quaternions (x, y, z, w), shape (K, 4)."""
        from scipy.spatial.transform import Rotation

        return np.asarray(Rotation.from_matrix(self.rotation).as_quat())

    def to_record(self, robot: Robot, policy: str = "") -> SimulationRecord:
        """The artifact form of this run (:mod:`lwcpl_cli.artifacts.simulation`)."""
        run: dict[str, NDArray[Any]] = {
            "t": self.t, "q": self.q, "u": self.u, "tool_position": self.position,
            "tool_orientation": self.quaternion, "wrench": self.wrench,
            "contact": self.contact.astype(np.uint8), "contact_points": self.contact_points,
            "alignment_deg": alignment_error_deg(self.rotation, self.position, self.surface),
        }
        return SimulationRecord(
            run=run, robot=robot.describe(), surface=self.surface.describe(),
            controller=asdict(self.config.controller), metrics=self.metrics.reproducible(),
            circle_centre=self.centre, circle_radius=self.radius, first_contact=self.first_contact,
            dt=self.config.dt, policy=policy,
        )


def start_configuration(robot: Robot, config: SimulationConfig) -> Array:
    """The start pose: tool ``standoff`` off the apex, z_T along −n turned by ``tilt_deg``."""
    s = config.surface
    z = -s.normal
    if config.tilt_deg:
        side = perpendicular_axes(z, helper=1)[1]  # z × world y: tilt about the y-ish axis
        a = np.radians(config.tilt_deg)
        z = np.cos(a) * z + np.sin(a) * side
    return solve_start_pose(robot, s.apex + config.standoff * s.normal, z, config.q_seed)


def simulate(
    robot: Robot,
    policy: NullSpacePolicy | None,
    config: SimulationConfig,
    *,
    progress: Callable[[float], None] | None = None,
) -> SimulationResult:
    """Run the closed loop u = J_F⁺ b + (I − J_F⁺ J_F) π̃(q) (eqs. 38-39) in PyBullet.

    Parameters
    ----------
    robot : Robot
        The robot to simulate (n joints).
    policy : NullSpacePolicy or None
        π̃: anything with ``predict(q (1, n), context) -> (1, n)``; None for no null-space
        motion.
    config : SimulationConfig
        Surface, duration and step (s), controller gains, sponge, sensor noise, seed.
    progress : callable, optional
        Called with the fraction done, every 240 steps.

    Returns
    -------
    SimulationResult
        K = duration/dt rows: t (K,), q and u (K, n), tool position (K, 3) and rotation
        (K, 3, 3), wrench (K, 6), contact (K,), and the run's metrics.

    Raises
    ------
    SimulationError
        The tool never touches the surface (exit 7).
    """
    q0 = start_configuration(robot, config)
    steps = int(round(config.duration / config.dt))
    rec = _Recorder(steps, robot.nq)
    with World(robot, config.surface, dt=config.dt, sponge=config.sponge, sensor=config.sensor, seed=config.seed) as world:
        world.reset(q0)
        wall = time.perf_counter()
        loop = _Loop(robot, policy, config)
        for k in range(steps):
            loop.step(world, k, rec)
            if progress is not None and k % 240 == 0:
                progress(k / steps)
        wall = time.perf_counter() - wall
    if loop.first < 0:
        raise _never_reached(config, rec)
    result = _result(robot, config, rec, loop, wall, policy)
    if result.metrics.contact_fraction < 0.995:
        warnings.warn(
            f"the tool lost contact in {100 * (1 - result.metrics.contact_fraction):.1f} % of the steps after first contact",
            stacklevel=2,
        )
    # a replay partly outside the fields is common on new surfaces (the force task holds the
    # tool, the table shows the share); mostly outside, the policy is not the demonstrated one
    inside = result.metrics.in_fields_fraction
    if inside is not None and inside < 0.5:
        warnings.warn(
            f"{100 * (1 - inside):.1f} % of the steps after first contact were far from every "
            "receptive field of the policy (weight < 0.01): π̃ was extrapolated beyond the demonstrations there",
            stacklevel=2,
        )
    return result


class _Loop:
    """State carried from step to step: the controller, the context, first contact."""

    def __init__(self, robot: Robot, policy: NullSpacePolicy | None, config: SimulationConfig) -> None:
        self.tool, self.policy, self.config = ToolModel(robot), policy, config
        self.controller = AlignmentController(config.controller, config.dt)
        self.first = -1
        self.context: Any = None
        self.centre = np.full(3, np.nan)
        self.radius = config.circle_radius if config.circle_radius is not None else config.default_radius

    def step(self, world: World, k: int, rec: _Recorder) -> None:
        q = world.joint_positions()
        t, rot, jac = self.tool.state(q)
        wrench, n_points = world.contact_wrench(t, rot)
        if abs(wrench[2]) > UNSTABLE_FORCE * self.config.controller.force_target:
            raise SimulationError(
                f"the loop went unstable: normal force {wrench[2]:.0f} N at t = {k * self.config.dt:.3f} s "
                f"(target {self.config.controller.force_target:g} N); lower the gains or use --inverse right"
            )
        if n_points and self.first < 0:
            self._first_contact(k, t)
        pi = None
        if self.context is not None and self.policy is not None:
            states = ToolStates(t[None], rot[None], jac[None])
            pi = np.asarray(self.policy.predict(q[None, :], self.context, states=states), dtype=float)[0]
        u = self.controller.command(rot, jac, wrench, pi)
        if not np.all(np.isfinite(u)):
            raise SimulationError(f"the controller asked for non-finite joint speeds at t = {k * self.config.dt:.3f} s")
        rec.put(k, k * self.config.dt, q, u, t, rot, wrench, n_points)
        world.step(u)

    def _first_contact(self, k: int, t: Array) -> None:
        self.first = k
        c = self.config
        self.centre = np.asarray(c.centre, float) if c.centre is not None else t.copy()
        self.context = WipingContext(centre=self.centre, radius=float(self.radius))


class _Recorder:
    def __init__(self, steps: int, n: int) -> None:
        self.t = np.zeros(steps)
        self.q, self.u = np.zeros((steps, n)), np.zeros((steps, n))
        self.position, self.rotation = np.zeros((steps, 3)), np.zeros((steps, 3, 3))
        self.wrench = np.zeros((steps, 6))
        self.points = np.zeros(steps, dtype=np.int32)

    def put(self, k: int, t: float, q: Array, u: Array, pos: Array, rot: Array, w: Array, n_points: int) -> None:
        self.t[k], self.q[k], self.u[k] = t, q, u
        self.position[k], self.rotation[k], self.wrench[k], self.points[k] = pos, rot, w, n_points


def _never_reached(config: SimulationConfig, rec: _Recorder) -> SimulationError:
    gap = float(config.surface.distance(rec.position[-1:])[0]) if len(rec.t) else float("nan")
    return SimulationError(
        f"the tool never reached the {config.surface.kind} surface within {config.duration:g} s "
        f"(still {gap * 1000:.1f} mm away at the end); lower --standoff, lengthen --duration or move the surface"
    )


def _result(
    robot: Robot, config: SimulationConfig, rec: _Recorder, loop: _Loop, wall: float, policy: NullSpacePolicy | None
) -> SimulationResult:
    arrays: dict[str, NDArray[Any]] = {"t": rec.t, "position": rec.position, "rotation": rec.rotation, "wrench": rec.wrench, "contact": rec.points > 0}
    fields = getattr(policy, "fields_", None)
    metrics = compute_metrics(
        arrays, config.surface, first=loop.first, force_target=config.controller.force_target,
        centre=loop.centre, radius=loop.radius, settle_s=config.settle_s, wall_seconds=wall,
        support=None if fields is None else fields.support(rec.q),
    )
    return SimulationResult(
        t=rec.t, q=rec.q, u=rec.u, position=rec.position, rotation=rec.rotation, wrench=rec.wrench,
        contact=rec.points > 0, contact_points=rec.points, surface=config.surface, centre=loop.centre,
        radius=float(loop.radius), first_contact=loop.first, metrics=metrics, config=config,
        joint_names=robot.joint_names,
    )
