"""A small, independent ground-truth generator for the core tests.

Constrained wiping on flat surfaces: e = [n·(t_T − p), n·x_T, n·y_T], A = ∂e/∂q,
b = −Kp e, π = J_ρ⁺ κ + N_ρ γ with κ = ω c⊥_ρ + k c_ρ (1 − r/‖c_ρ‖) and a posture γ;
u = A⁺ b + N π integrated with explicit Euler. Written with plain numpy on the tool
kinematics (not with lwcpl's regressors) so that tests cross-check them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lwcpl_cli.kinematics import tool_states

HOME = np.array([0.0, 0.7, 0.0, -1.4, 0.0, 1.0, 0.0])


def rot_rp(roll: float, pitch: float) -> np.ndarray:
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx


@dataclass
class TruthDemo:
    q: np.ndarray
    u: np.ndarray
    pi: np.ndarray
    ns: np.ndarray
    ts: np.ndarray
    N: np.ndarray
    A: np.ndarray
    b: np.ndarray
    normal: np.ndarray
    centre: np.ndarray
    radius: float


def _pinv(a: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(a)


def true_policy(states, q, centre, radius, omega=2.0, k_r=2.0, q0=HOME, k_p=0.5):
    """π(q) for a batch: circular wiping in the tool plane + posture in its null space."""
    rot = states.rotation
    jv = states.jacobian[:, :3, :]
    j_rho = np.stack([np.einsum("ki,kin->kn", rot[:, :, 0], jv), np.einsum("ki,kin->kn", rot[:, :, 1], jv)], axis=1)
    d = centre - states.position
    c = np.stack([np.einsum("ki,ki->k", rot[:, :, 0], d), np.einsum("ki,ki->k", rot[:, :, 1], d)], axis=1)
    nc = np.linalg.norm(c, axis=1, keepdims=True)
    perp = np.stack([-c[:, 1], c[:, 0]], axis=1)
    kappa = omega * perp + k_r * c * (1 - radius / nc)
    jp = _pinv(j_rho)
    n_rho = np.eye(q.shape[1]) - jp @ j_rho
    gamma = -k_p * np.tanh(q - q0)
    return np.einsum("kna,ka->kn", jp, kappa) + np.einsum("kij,kj->ki", n_rho, gamma)


def surface_demo(robot, roll, pitch, rng, n_traj=3, steps=150, dt=0.02, kp=5.0, spread=0.25, radius=0.05,
                 distance_normal=None, sphere_radius=None):
    """One flat surface through the home tool point, tilted by roll/pitch.

    ``distance_normal`` (3,): keep the tool's distance along this direction instead of the
    surface normal (a task of the closed form's family that is not eq. 25's: the tool is
    aligned with one normal and slides on a plane of another). ``sphere_radius`` (m): a
    sphere touching that plane at the home tool point instead of the plane (a curved surface:
    the normal follows the tool, n = (t_T − c)/‖t_T − c‖, e = [‖t_T − c‖ − R, n·x_T, n·y_T]).
    """
    home = tool_states(robot, HOME[None])
    normal = rot_rp(roll, pitch) @ np.array([0.0, 0.0, 1.0])
    dist_n = normal if distance_normal is None else np.asarray(distance_normal, float) / np.linalg.norm(distance_normal)
    point = home.position[0] - 0.0 * normal
    centre = point + 0.06 * (home.rotation[0][:, 0] - normal * (normal @ home.rotation[0][:, 0]))
    q = HOME + rng.uniform(-spread, spread, size=(n_traj, 7))
    out = {k: [] for k in ("q", "u", "pi", "ns", "ts", "N", "A", "b")}
    for _ in range(steps):
        st = tool_states(robot, q)
        jv, jw = st.jacobian[:, :3, :], st.jacobian[:, 3:, :]
        x, y = st.rotation[:, :, 0], st.rotation[:, :, 1]
        dx = np.cross(jw, x[:, :, None], axis=1)
        dy = np.cross(jw, y[:, :, None], axis=1)
        if sphere_radius is None:
            a = np.stack([dist_n @ jv, normal @ dx, normal @ dy], axis=1)
            e = np.stack([(st.position - point) @ dist_n, x @ normal, y @ normal], axis=1)
        else:
            rel = st.position - (point - sphere_radius * normal)
            rho = np.linalg.norm(rel, axis=1)
            n_k = rel / rho[:, None]
            dn = (np.eye(3) - n_k[:, :, None] * n_k[:, None, :]) @ jv / rho[:, None, None]  # ∂n/∂q
            a = np.stack([np.einsum("ki,kin->kn", n_k, jv),
                          np.einsum("ki,kin->kn", n_k, dx) + np.einsum("ki,kin->kn", x, dn),
                          np.einsum("ki,kin->kn", n_k, dy) + np.einsum("ki,kin->kn", y, dn)], axis=1)
            e = np.stack([rho - sphere_radius, np.sum(x * n_k, axis=1), np.sum(y * n_k, axis=1)], axis=1)
        b = -kp * e
        ap = _pinv(a)
        n_proj = np.eye(7) - ap @ a
        pi = true_policy(st, q, centre, radius)
        ts = np.einsum("kns,ks->kn", ap, b)
        ns = np.einsum("kij,kj->ki", n_proj, pi)
        u = ts + ns
        for key, val in zip(out, (q.copy(), u, pi, ns, ts, n_proj, a, b), strict=True):
            out[key].append(val)
        q = q + dt * u
    arr = {k: np.concatenate(np.swapaxes(np.array(v), 0, 1), axis=0) for k, v in out.items()}
    return TruthDemo(**arr, normal=normal, centre=centre, radius=radius)


def free_motion(seed, samples=2000, rate=100.0, noise=1e-3, q0=HOME):
    """Free motion: each joint a sum of three random sinusoids (0.05-0.3 rad, 0.05-0.4 Hz), u
    its exact derivative plus white noise of ``noise`` rad/s. No constraint holds."""
    rng = np.random.default_rng(seed)
    t = np.arange(samples) / rate
    amp = rng.uniform(0.05, 0.3, (3, 7))
    omega = rng.uniform(0.2, 1.5, (3, 7)) * 2 * np.pi / 4
    phase = rng.uniform(0, 2 * np.pi, (3, 7))
    arg = omega[:, None, :] * t[None, :, None] + phase[:, None, :]
    q = q0 + np.einsum("mj,mkj->kj", amp, np.sin(arg))
    u = np.einsum("mj,mkj->kj", amp * omega, np.cos(arg))
    return q, u + noise * rng.standard_normal(u.shape)
