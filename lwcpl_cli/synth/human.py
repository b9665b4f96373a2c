"""Human-demonstrator mode: logs a real robot would record while a person wipes (Section VI-B).

Each demonstration, one per surface orientation, 100 Hz, ≈2000 samples (≈20 s):

1. approach, out of contact: the tool hovers 1-2 cm above the surface, held as it was
   picked up (pointing down, so misaligned by the surface's tilt); then the person brings
   it down and aligns it in one go: both targets step (press depth, alignment zero) and
   the task b = −Kp (e − e*) closes both errors exponentially. The tool lands still
   misaligned by a few degrees and finishes aligning in contact — a transient that obeys
   the flat task model exactly and makes the data rich enough for the closed form;
2. contact: the person presses the sponge in by ``press_depth`` (with slow variation),
   wipes circles at a pace that varies (ω scaled by a slowly varying factor), and keeps
   correcting the alignment towards what the person takes for flat: a bias that follows
   the tool's position on the surface (≈2° of tilt and ≈1 mm of depth across the circle),
   e*(x) = G (t_T − t_0), with which b = −Kp (e − e*) stays exactly in the span of
   Φ_b = [t_T; x_T; y_T; 1] (only W_b changes; A and N do not). Optional knocks
   (``knock_deg`` > 0) add short bursts of misalignment that no regressor models;
3. retreat: the tool lifts off (the distance target steps up: the two or three samples
   still in contact after the step are the only in-contact samples off the model).

Motion: u = A⁺b + Nπ with b = −Kp (e − e*(t)), e* the phase's targets, integrated with RK4
so that the logged positions differentiate back to u. Recorded: joint positions with 1e-5 rad
of encoder noise, velocities as a driver publishes them (its own filtered finite difference:
noisy and lagging, :func:`driver_signals`), and the wrench of :mod:`lwcpl_cli.synth.contact`
with noise.
The truth (A, b, N, π, ts, ns at the true states) keeps the demonstrator's actual targets.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.demos import DemoTruth, Truth
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.robots import TOOL_FRAME, Robot
from lwcpl_cli.synth.contact import SpongeModel, contact_wrench
from lwcpl_cli.synth.ground_truth_policy import PolicyParams
from lwcpl_cli.geometry import normal_from_roll_pitch
from lwcpl_cli.synth.rollout import Contexts, Parts, decompose
from lwcpl_cli.synth.surface import Surface

Array = NDArray[np.float64]
START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z, the first log's first sample


@dataclass(frozen=True)
class HumanConfig:
    """Parameters of the human-demonstrator mode (SI units; degrees where named so)."""

    orientations: int = 12
    rate_hz: float = 100.0
    approach_s: tuple[float, float] = (1.6, 2.4)
    contact_s: tuple[float, float] = (15.0, 17.0)
    retreat_s: tuple[float, float] = (1.4, 2.0)
    hover: tuple[float, float] = (0.01, 0.02)  # m above the surface at the start
    lift: float = 0.04  # m above the surface at the end
    press_depth: float = 0.005  # m of sponge compression (≈10 N with the default sponge)
    press_variation: float = 0.0  # m, slow variation of the press depth (breaks b = W_b Φ_b)
    speed_variation: float = 0.25  # relative amplitude of the pace's slow variation
    bias_tilt_deg: float = 2.0  # tilt bias: this many degrees per radius of tool travel
    bias_depth: float = 0.001  # m of depth bias per radius of tool travel
    knock_deg: float = 0.0  # largest misalignment target of a knock (0: no knocks)
    correction_every_s: tuple[float, float] = (0.8, 2.0)
    correction_s: tuple[float, float] = (0.1, 0.3)  # duration of a knock
    max_tilt_deg: float = 30.0
    radius: float = 0.05
    centre_offset: float = 0.005  # m, how far from the circle's rim the tool comes down
    start_spread: float = 0.08  # rad around home
    # sensor model, stated before any estimator was run on it (issue 17): the driver samples
    # its encoders at ``driver_rate_hz`` with ``joint_noise`` of white noise (≈1e-5 rad: what
    # real JointState logs of robots at rest show), publishes positions at ``rate_hz``, and
    # publishes as velocity its own estimate: the backward difference of its encoder
    # positions, low-passed (first order, ``velocity_cutoff_hz``) — noisy and lagging.
    joint_noise: float = 1e-5  # rad
    driver_rate_hz: float = 1000.0
    velocity_cutoff_hz: float = 50.0
    force_noise: float = 0.05  # N
    torque_noise: float = 0.002  # N·m
    # sensor resolutions (powers of two, as encoder counts and ADC steps are): they are
    # also what lets zstd compress the logs, since the values carry no random low bits
    joint_resolution: float = 2.0**-21  # rad (4.8e-7)
    velocity_resolution: float = 2.0**-12  # rad/s (2.4e-4)
    force_resolution: float = 2.0**-7  # N (7.8e-3)
    torque_resolution: float = 2.0**-11  # N·m (4.9e-4)
    sponge: SpongeModel = field(default_factory=SpongeModel)
    # a firm radial gain: a person keeps to the circle (the residual of ingest's circle
    # fit stays under 10 % of the radius, as in the paper's Fig. 5)
    params: PolicyParams = field(default_factory=lambda: PolicyParams(k=8.0))


def demo_name(index: int) -> str:
    return f"wipe_{index + 1:02d}"


def _smoothstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass(frozen=True)
class Schedule:
    """What one demonstrator aims for over time; every field maps t (s) to targets."""

    t_contact: float
    t_retreat: float
    t_end: float
    hover: float
    depth_phase: float
    speed_phases: tuple[float, float]
    jumps: Array  # (J,) times of knocks
    durations: Array  # (J,)
    angles: Array  # (J, 2) peak misalignment targets of the knocks, rad
    initial: Array = field(default_factory=lambda: np.zeros(2))  # alignment error at t = 0
    bias: Array = field(default_factory=lambda: np.zeros((3, 3)))  # G, (3, 3), per metre
    bias_origin: Array = field(default_factory=lambda: np.zeros(3))  # t_0, m

    def pose_bias(self, position: Array) -> Array:
        """The demonstrator's alignment bias G (t_T − t_0) at tool positions (M, 3) -> (M, 3)."""
        return (position - self.bias_origin) @ self.bias.T

    @property
    def t_press(self) -> float:
        """When the person starts pressing down; touch-down follows ≈0.4 s later."""
        return self.t_contact - 0.5

    def distance(self, t: float, cfg: HumanConfig) -> float:
        """Distance target: hover, then press (−depth), then lift. Steps, not ramps: the
        task b = −Kp (e − e*) then moves the tool exponentially, and every in-contact
        sample but the few of lift-off has the same constant target — the flat task model
        holds exactly (a ramped target would not be in the span of Φ_b)."""
        if t < self.t_press:
            return self.hover
        if t < self.t_retreat:
            return -(cfg.press_depth + cfg.press_variation * np.sin(2 * np.pi * 0.13 * t + self.depth_phase))
        return cfg.lift

    def misalignment(self, t: float) -> Array:
        """Misalignment target: sin² bursts of the knocks, zero between them (rad, (2,))."""
        x = (t - self.jumps) / self.durations
        bump = np.where((x > 0) & (x < 1), np.sin(np.pi * np.clip(x, 0, 1)) ** 2, 0.0)
        return bump @ self.angles

    def speed(self, t: float, cfg: HumanConfig) -> float:
        on = float(_smoothstep(np.array(t - self.t_contact + 0.5)))
        off = 1.0 - float(_smoothstep(np.array(t - self.t_retreat + 1.0)))
        a, b = self.speed_phases
        pace = 1 + cfg.speed_variation * np.sin(2 * np.pi * 0.11 * t + a) + 0.1 * np.sin(2 * np.pi * 0.37 * t + b)
        return on * off * pace

    def target(self, t: float, cfg: HumanConfig, position: Array) -> Array:
        """e* (3,) at time t, tool at ``position`` (3,): distance target (negative: pressed in), then alignment.

        The tool is held as it was picked up (``initial``) until the press, then aligned
        while it comes down (see the module docstring).
        """
        align = (self.initial if t < self.t_press else 0.0) + np.sin(self.misalignment(t))
        return np.array([self.distance(t, cfg), *align]) + self.pose_bias(position[None])[0]


def draw_bias(rng: np.random.Generator, surface: Surface, cfg: HumanConfig) -> Array:
    """G (3, 3): each task row's bias grows along a random in-plane direction, per metre."""
    e1, e2 = surface.in_plane_axes()
    slope = np.array([cfg.bias_depth, *[np.deg2rad(cfg.bias_tilt_deg)] * 2]) / cfg.radius
    a = rng.uniform(0, 2 * np.pi, size=3)
    dirs = np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2
    return slope[:, None] * dirs


def _rim_centres(rng: np.random.Generator, surfaces: list[Surface], radius: float, jitter: float) -> Array:
    """Centres one radius (± ``jitter``) from each surface's point: the person puts the tool down on the rim."""
    out = []
    for s in surfaces:
        e1, e2 = s.in_plane_axes()
        a = rng.uniform(0, 2 * np.pi)
        dist = radius + rng.uniform(-jitter, jitter)
        out.append(s.point + dist * (np.cos(a) * e1 + np.sin(a) * e2))
    return np.array(out)


def draw_schedule(rng: np.random.Generator, cfg: HumanConfig) -> Schedule:
    t_contact = rng.uniform(*cfg.approach_s)
    t_retreat = t_contact + rng.uniform(*cfg.contact_s)
    t_end = t_retreat + rng.uniform(*cfg.retreat_s)
    jumps = [t_contact + rng.uniform(*cfg.correction_every_s)]
    while jumps[-1] < t_retreat - 1.5:
        jumps.append(jumps[-1] + rng.uniform(*cfg.correction_every_s))
    limit = np.deg2rad(cfg.knock_deg)
    angles = rng.uniform(-limit, limit, size=(len(jumps), 2))
    return Schedule(
        t_contact=t_contact, t_retreat=t_retreat, t_end=t_end, hover=rng.uniform(*cfg.hover),
        depth_phase=rng.uniform(0, 2 * np.pi), speed_phases=(rng.uniform(0, 2 * np.pi), rng.uniform(0, 2 * np.pi)),
        jumps=np.array(jumps), durations=rng.uniform(*cfg.correction_s, size=len(jumps)), angles=angles,
    )


@dataclass
class HumanDemo:
    """One demonstration: the log to write and its truth."""

    name: str
    log: JointLog
    truth: DemoTruth


def quantise(x: Array, step: float | Array) -> Array:
    """Round to a sensor's resolution ``step``."""
    return np.round(x / step) * step


def _rk4(f: Callable[[Array, float], Parts], q: Array, t: float, dt: float) -> tuple[Parts, Array]:
    p1 = f(q, t)
    k1 = p1.u
    k2 = f(q + 0.5 * dt * k1, t + 0.5 * dt).u
    k3 = f(q + 0.5 * dt * k2, t + 0.5 * dt).u
    k4 = f(q + dt * k3, t + dt).u
    return p1, q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate_human(robot: Robot, cfg: HumanConfig, seed: int) -> list[HumanDemo]:
    """All demonstrations of one run, integrated together (one row per orientation)."""
    rng = np.random.default_rng(seed)
    m = cfg.orientations
    tilt = np.deg2rad(cfg.max_tilt_deg)
    angles = rng.uniform(-tilt, tilt, size=(m, 2))
    home = np.asarray(cfg.params.home, dtype=float)
    q0 = home + rng.uniform(-cfg.start_spread, cfg.start_spread, size=(m, home.size))
    schedules = [draw_schedule(rng, cfg) for _ in range(m)]
    start = tool_states(robot, q0).position
    surfaces = [
        Surface(n, start[i] - s.hover * n, float(r), float(p))
        for i, ((r, p), s) in enumerate(zip(angles, schedules, strict=True))
        for n in [normal_from_roll_pitch(r, p)]
    ]
    states0 = tool_states(robot, q0)
    for i, su in enumerate(surfaces):
        initial = np.array([states0.x_axis[i] @ su.normal, states0.y_axis[i] @ su.normal])
        schedules[i] = replace(schedules[i], initial=initial, bias=draw_bias(rng, su, cfg))
    centres = _rim_centres(rng, surfaces, cfg.radius, cfg.centre_offset)
    for i in range(m):
        schedules[i] = replace(schedules[i], bias_origin=centres[i])
    ctx = Contexts(
        normal=np.array([s.normal for s in surfaces]),
        point=np.array([s.point for s in surfaces]),
        centre=centres,
        radius=np.full(m, cfg.radius),
    )
    dt = 1.0 / cfg.rate_hz
    steps = int(np.ceil(max(s.t_end for s in schedules) * cfg.rate_hz)) + 1

    def velocity(q: Array, t: float) -> Parts:
        position = tool_states(robot, q).position
        target = np.array([s.target(t, cfg, position[i]) for i, s in enumerate(schedules)])
        speed = np.array([s.speed(t, cfg) for s in schedules])
        return decompose(robot, q, ctx, cfg.params, target=target, speed=speed)

    qs, parts, q = [], [], q0.copy()
    for k in range(steps):
        p, q_next = _rk4(velocity, q, k * dt, dt)
        qs.append(q)
        parts.append(p)
        q = q_next
    noise_rng = np.random.default_rng([seed, 0x68756D61])
    return [
        _demo(robot, i, cfg, surfaces[i], centres[i], schedules[i], qs, parts, noise_rng)
        for i in range(m)
    ]


def _demo(
    robot: Robot, i: int, cfg: HumanConfig, surface: Surface, centre: Array, sched: Schedule,
    qs: list[Array], parts: list[Parts], rng: np.random.Generator,
) -> HumanDemo:
    k = int(np.floor(sched.t_end * cfg.rate_hz)) + 1
    row = {key: np.stack([getattr(p, key)[i] for p in parts[:k]]) for key in ("A", "b", "pi", "ts", "ns", "N")}
    q = np.stack([x[i] for x in qs[:k]])
    pos = np.stack([p.states.position[i] for p in parts[:k]])
    rot = np.stack([p.states.rotation[i] for p in parts[:k]])
    jv = np.stack([p.states.jacobian[i, :3] for p in parts[:k]])
    u = row["ts"] + row["ns"]
    t = np.arange(k) / cfg.rate_hz
    wrench = contact_wrench(pos, rot, np.einsum("kij,kj->ki", jv, u), surface.normal, surface.point, cfg.sponge)
    in_contact = wrench[:, 2] > 0
    scale = np.array([cfg.force_noise] * 3 + [cfg.torque_noise] * 3)
    step = np.array([cfg.force_resolution] * 3 + [cfg.torque_resolution] * 3)
    t_ns = START_NS + i * 60_000_000_000 + np.round(t * 1e9).astype(np.int64)
    position, velocity = driver_signals(t, q, u, cfg, rng)
    log = JointLog(
        joint_names=tuple(robot.joint_names),
        t_ns=t_ns,
        position=quantise(position, cfg.joint_resolution),
        velocity=quantise(velocity, cfg.velocity_resolution),
        wrench_t_ns=t_ns.copy(),
        wrench=quantise(wrench + scale * rng.standard_normal(wrench.shape), step),
        wrench_frame=TOOL_FRAME,
    )
    truth = DemoTruth(
        t=t, q=q, u=u, pi=row["pi"], ns=row["ns"], ts=row["ts"], N=row["N"], A=row["A"], b=row["b"],
        surface_normal=surface.normal, surface_point=surface.point, circle_centre=centre,
        circle_radius=cfg.radius, in_contact=in_contact, roll=surface.roll, pitch=surface.pitch,
        log=f"{demo_name(i)}.mcap",
    )
    return HumanDemo(demo_name(i), log, truth)


def driver_signals(t: Array, q: Array, u: Array, cfg: HumanConfig, rng: np.random.Generator) -> tuple[Array, Array]:
    """Positions and velocities a driver publishes at times ``t`` (K,) for the true q, u (K, n).

    The driver reads its encoders at ``cfg.driver_rate_hz`` (white noise ``cfg.joint_noise``),
    publishes the reading as position, and as velocity the backward difference of its readings
    low-passed (first order, ``cfg.velocity_cutoff_hz``): the true velocity delayed by the
    filter's time constant plus half a driver period, plus the filtered difference noise
    (≈2.5e-3 rad/s RMS at 1 kHz, 50 Hz, 1e-5 rad: measured, the differenced noise is mostly high frequency).
    """
    from scipy.signal import lfilter

    dt = 1.0 / cfg.driver_rate_hz
    tau = 1.0 / (2.0 * np.pi * cfg.velocity_cutoff_hz)
    alpha = dt / (tau + dt)
    steps = int(np.ceil((t[-1] - t[0]) / dt)) + 2
    encoder = cfg.joint_noise * rng.standard_normal((steps, u.shape[1]))
    noise = lfilter([alpha], [1.0, alpha - 1.0], np.diff(encoder, axis=0) / dt, axis=0)
    at = np.minimum(np.round((t - t[0]) / dt).astype(int), noise.shape[0] - 1)
    lagged = np.stack([np.interp(t - tau - 0.5 * dt, t, u[:, j]) for j in range(u.shape[1])], axis=1)
    return q + encoder[at + 1], lagged + noise[at]


def human_truth(robot: Robot, demos: list[HumanDemo], cfg: HumanConfig) -> Truth:
    policy = {**cfg.params.describe(), "sponge_stiffness": cfg.sponge.stiffness, "press_depth": cfg.press_depth}
    return Truth(demos={d.name: d.truth for d in demos}, robot=robot.describe(), mode="human", policy=policy)
