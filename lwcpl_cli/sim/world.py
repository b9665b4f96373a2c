"""The PyBullet world: a KUKA iiwa with a soft sponge pad, a surface, and the contact wrench.

The arm is the pybullet_data URDF that pinocchio also loads (:mod:`lwcpl_cli.robots`), with
one fixed link added: the sponge pad, 19 spheres of 6 mm radius in a hexagon whose lowest
points lie on the tool point. The pad's contact stiffness is split over its spheres
(PyBullet counts stiffness per contact point), so the pad has ``stiffness`` N/m in total:
≈3 mm of compression at 10 N without the force spikes of a rigid tool (SIM_NOTES.md).

The wrench is summed from ``getContactPoints`` — the force the tool exerts on the surface
and its moment about the tool point, both in tool axes — so it holds no tool weight or
inertia. Sensor noise (N, Nm standard deviation) and a first-order low-pass filter are
optional.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.c_stderr import quiet_c_stderr
from lwcpl_cli.errors import SimulationError
from lwcpl_cli.robots import Robot
from lwcpl_cli.sim.surfaces import Surface

PAD_LINK = "lwcpl_sponge"


@dataclass(frozen=True)
class SpongeSpec:
    """The compliant pad: sphere radius and spacing (m), total stiffness (N/m), friction.

    The contact damping is kept low: the moment it adds is proportional to the tool's
    rotation speed, which closes an algebraic loop with the torque gain and makes the loop
    alternate step by step once Kp·damping-moment exceeds one (measured: unstable at torque
    gain 20 with damping 11, stable to 80 with 2.7).
    """

    sphere_radius: float = 0.006
    spacing: float = 0.011
    stiffness: float = 3000.0
    damping: float = 2.7  # PyBullet contactDamping; higher values limit the torque gain
    friction: float = 0.3

    def centres(self, tool_offset: NDArray[np.float64]) -> NDArray[np.float64]:
        """Sphere centres in tip-link axes, shape (19, 3): a hexagon of two rings."""
        pts = [np.zeros(2)]
        for ring in (1, 2):
            for k in range(6 * ring):
                corner, step = divmod(k, ring)
                a0, a1 = np.radians(60 * corner), np.radians(60 * (corner + 1))
                p0, p1 = np.array([np.cos(a0), np.sin(a0)]), np.array([np.cos(a1), np.sin(a1)])
                pts.append(ring * self.spacing * (p0 + (p1 - p0) * step / ring))
        xy = np.array(pts)
        z = np.full((len(xy), 1), tool_offset[2] - self.sphere_radius)
        return np.hstack([xy + tool_offset[:2], z])


@dataclass(frozen=True)
class SensorSpec:
    """F/T measurement: noise std of force (N) and moment (Nm), low-pass factor α in (0, 1]."""

    force_noise: float = 0.0
    moment_noise: float = 0.0
    alpha: float = 1.0


def tool_urdf(robot: Robot, sponge: SpongeSpec) -> str:
    """The robot's URDF text with absolute mesh paths and the sponge link appended."""
    text = robot.urdf.read_text()
    base = robot.urdf.parent
    text = re.sub(r'filename="(?!/)([^"]+)"', lambda m: f'filename="{(base / m.group(1)).as_posix()}"', text)
    spheres = "".join(
        f'<collision><origin xyz="{c[0]:.6f} {c[1]:.6f} {c[2]:.6f}"/>'
        f'<geometry><sphere radius="{sponge.sphere_radius}"/></geometry></collision>'
        for c in sponge.centres(robot.tool_offset)
    )
    z = robot.tool_offset[2]
    # visuals only (videos and viewers; no physics): a holder down to the pad, and the pad as
    # one yellow disc around its spheres
    pad_r, pad_h = 2 * sponge.spacing + sponge.sphere_radius, 2 * sponge.sphere_radius
    length = max(z - 0.04 - pad_h, 0.01)
    holder = (
        f'<visual><origin xyz="0 0 {0.04 + length / 2:.4f}"/><geometry><cylinder radius="0.03" '
        f'length="{length:.4f}"/></geometry></visual>'
    )
    holder += (
        f'<visual><origin xyz="{robot.tool_offset[0]:.6f} {robot.tool_offset[1]:.6f} {z - pad_h / 2:.6f}"/>'
        f'<geometry><cylinder radius="{pad_r:.4f}" length="{pad_h:.4f}"/></geometry>'
        '<material name="lwcpl_sponge"><color rgba="0.95 0.78 0.2 1"/></material></visual>'
    )
    link = (
        f'<link name="{PAD_LINK}"><inertial><origin xyz="0 0 {z:.4f}"/><mass value="0.05"/>'
        '<inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>'
        f"{holder}{spheres}</link>"
        f'<joint name="{PAD_LINK}_joint" type="fixed"><parent link="{robot.tip_frame}"/>'
        f'<child link="{PAD_LINK}"/><origin xyz="0 0 0"/></joint>'
    )
    return text.replace("</robot>", link + "</robot>")


class World:
    """One PyBullet DIRECT client holding the arm, its sponge and a surface.

    Parameters
    ----------
    robot : the pinocchio robot; its URDF, joint names and tool offset are used here.
    surface : the surface to add.
    dt : physics time step, s (1/240 by default).
    solver_iterations : PyBullet constraint-solver iterations per step.
    """

    def __init__(
        self,
        robot: Robot,
        surface: Surface,
        *,
        dt: float = 1.0 / 240.0,
        sponge: SpongeSpec = SpongeSpec(),  # noqa: B008 - frozen dataclass
        sensor: SensorSpec = SensorSpec(),  # noqa: B008
        seed: int = 0,
        max_torque: float = 300.0,
        solver_iterations: int = 20,
    ) -> None:
        with quiet_c_stderr():
            import pybullet as pb

        self.pb, self.robot, self.surface, self.dt = pb, robot, surface, dt
        self.sensor, self.max_torque, self.solver_iterations = sensor, max_torque, solver_iterations
        self._rng = np.random.default_rng(seed)
        self._filtered: NDArray[np.float64] | None = None
        with quiet_c_stderr():
            self.client = pb.connect(pb.DIRECT)
        try:
            self._build(sponge)
        except Exception:
            self.close()
            raise

    def _build(self, sponge: SpongeSpec) -> None:
        pb, c = self.pb, self.client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(self.dt, physicsClientId=c)
        # PyBullet's default of 50 solver iterations costs 40 % more per step and changed no
        # figure beyond the third digit on flat and cylinder runs; 5 made the force chatter
        pb.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, physicsClientId=c)
        with tempfile.TemporaryDirectory(prefix="lwcpl-sim-") as tmp:
            path = Path(tmp) / "robot_with_sponge.urdf"
            path.write_text(tool_urdf(self.robot, sponge))
            self.body = pb.loadURDF(str(path), useFixedBase=True, physicsClientId=c)
        self.joints, self.pad = self._index_joints()
        n = len(sponge.centres(self.robot.tool_offset))
        k = sponge.stiffness
        pb.changeDynamics(
            self.body, self.pad, contactStiffness=k / n, contactDamping=sponge.damping,
            lateralFriction=sponge.friction, physicsClientId=c,
        )
        self.surface_body = self.surface.create(pb, c)
        # only the sponge touches the surface: a large plate must not push the base or links
        for link in range(-1, pb.getNumJoints(self.body, physicsClientId=c)):
            if link != self.pad:
                pb.setCollisionFilterPair(self.body, self.surface_body, link, -1, 0, physicsClientId=c)
        pb.changeDynamics(self.surface_body, -1, lateralFriction=sponge.friction, physicsClientId=c)

    def _index_joints(self) -> tuple[list[int], int]:
        pb, c = self.pb, self.client
        by_name: dict[str, int] = {}
        pad = -1
        for j in range(pb.getNumJoints(self.body, physicsClientId=c)):
            info = pb.getJointInfo(self.body, j, physicsClientId=c)
            by_name[info[1].decode()] = j
            if info[12].decode() == PAD_LINK:
                pad = j
        missing = [n for n in self.robot.joint_names if n not in by_name]
        if missing or pad < 0:
            raise SimulationError(f"PyBullet model lacks joints {missing} or the sponge link; is {self.robot.urdf} the arm?")
        return [by_name[n] for n in self.robot.joint_names], pad

    def close(self) -> None:
        """Disconnect the client (safe to call twice)."""
        if self.client is not None and self.client >= 0:
            self.pb.disconnect(self.client)
            self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self, q: NDArray[np.float64]) -> None:
        """Place the arm at ``q`` (n,) at rest."""
        for j, qj in zip(self.joints, q, strict=True):
            self.pb.resetJointState(self.body, j, float(qj), 0.0, physicsClientId=self.client)
        self._filtered = None

    def step(self, u: NDArray[np.float64]) -> None:
        """Command joint speeds ``u`` (n,) rad/s for one physics step."""
        pb = self.pb
        pb.setJointMotorControlArray(
            self.body, self.joints, pb.VELOCITY_CONTROL, targetVelocities=list(map(float, u)),
            forces=[self.max_torque] * len(self.joints), physicsClientId=self.client,
        )
        pb.stepSimulation(physicsClientId=self.client)

    def joint_positions(self) -> NDArray[np.float64]:
        """Measured joint positions, shape (n,), rad."""
        states = self.pb.getJointStates(self.body, self.joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def contact_wrench(
        self, tool_position: NDArray[np.float64], tool_rotation: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], int]:
        """The wrench the pad exerts on the surface, about the tool point, in tool axes.

        Returns ``(w, n_points)``: w = [f; m] shape (6,), N and Nm (after the optional noise
        and low-pass filter), and the number of contact points.
        """
        pts = self.pb.getContactPoints(self.body, self.surface_body, self.pad, -1, physicsClientId=self.client)
        # PyBullet also reports points within its contact margin; only touching ones count
        pts = [p for p in pts if p[8] <= 0.0 or p[9] > 0.0]
        raw = _wrench_from_contacts(pts, tool_position, tool_rotation)
        return self._measure(raw), len(pts)

    def _measure(self, raw: NDArray[np.float64]) -> NDArray[np.float64]:
        s = self.sensor
        if s.force_noise > 0 or s.moment_noise > 0:
            std = np.r_[np.full(3, s.force_noise), np.full(3, s.moment_noise)]
            raw = raw + self._rng.normal(0.0, 1.0, 6) * std
        if s.alpha >= 1.0 or self._filtered is None:
            self._filtered = raw
        else:
            self._filtered = self._filtered + s.alpha * (raw - self._filtered)
        return self._filtered.copy()


def _wrench_from_contacts(
    points: Any, t: NDArray[np.float64], rotation: NDArray[np.float64]
) -> NDArray[np.float64]:
    # contactNormalOnB points from the surface (B) to the pad (A): the pad pushes along −n.
    if not points:
        return np.zeros(6)
    arr = np.array([(*p[6], *p[7], p[9], *p[11], p[10], *p[13], p[12]) for p in points])
    f = -(arr[:, 3:6] * arr[:, 6:7] + arr[:, 7:10] * arr[:, 10:11] + arr[:, 11:14] * arr[:, 14:15])
    r = arr[:, 0:3] - t
    # Σ r × f written out: np.cross costs more than the rest of this function at 19 points
    m = np.array([
        r[:, 1] @ f[:, 2] - r[:, 2] @ f[:, 1],
        r[:, 2] @ f[:, 0] - r[:, 0] @ f[:, 2],
        r[:, 0] @ f[:, 1] - r[:, 1] @ f[:, 0],
    ])
    return np.concatenate([rotation.T @ f.sum(axis=0), rotation.T @ m])
