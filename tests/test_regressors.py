import numpy as np

from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.regressors import (
    PolicyFeatures,
    circle_in_tool_plane,
    damped_pinv,
    per_sample_circles,
    kappa_psi,
    linear_psi,
    tilt_holding_jacobian,
    tool_plane_jacobian,
    wiping_psi,
    wiping_tilt_psi,
)


def _features(robot, k=6, seed=0):
    q = np.random.default_rng(seed).uniform(-1, 1, (k, 7))
    st = tool_states(robot, q)
    centre = st.position[0] + np.array([0.03, -0.02, 0.01])
    return PolicyFeatures(q, st, np.tile(centre, (k, 1)), np.full(k, 0.05))


def test_linear_psi_is_the_kronecker_product(robot):
    f = _features(robot)
    psi = linear_psi(f)
    c = circle_in_tool_plane(f.states, f.centre)
    for i in range(len(f.q)):
        phi = np.r_[f.q[i], c[i], 1.0]
        np.testing.assert_array_equal(psi[i], np.kron(phi[None], np.eye(7)))


def test_kappa_psi_is_tangent_and_radial(robot):
    c = np.array([[0.03, 0.04]])
    psi = kappa_psi(c, np.array([0.05]))
    assert abs(psi[0, :, 0] @ c[0]) < 1e-15  # c⊥ ⟂ c
    np.testing.assert_allclose(psi[0, :, 1], 0.0, atol=1e-15)  # on the circle: no radial pull


def test_wiping_regressors_move_the_tool_in_its_plane(robot):
    f = _features(robot)
    kappa = kappa_psi(circle_in_tool_plane(f.states, f.centre), f.radius)
    j_rho = tool_plane_jacobian(f.states)
    # J_ρ J_ρ⁺ Ψ_κ = Ψ_κ (eq. 34): the first two columns realise κ in the tool plane
    np.testing.assert_allclose(j_rho @ wiping_psi(f)[:, :, :2], kappa, atol=1e-9)
    tilt = wiping_tilt_psi(f)
    j_tau = tilt_holding_jacobian(f.states)
    np.testing.assert_allclose(j_tau @ tilt[:, :, :2], np.concatenate([kappa, np.zeros_like(kappa)], axis=1), atol=1e-9)
    # the posture block lives in the null space of J_τ (of J_ρ for the literal regressors)
    assert np.abs(j_tau @ tilt[:, :, 2:]).max() < 1e-9
    assert np.abs(j_rho @ wiping_psi(f)[:, :, 2:]).max() < 1e-9


def _svd_damped_pinv(a, damping):
    """Independent: V diag(σ / (σ² + λ²)) Uᵀ from the SVD."""
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    return vt.T @ np.diag(s / (s**2 + damping**2)) @ u.T


def test_damped_pinv_one_matrix_and_a_batch_match_the_svd_form():
    a = np.random.default_rng(4).normal(size=(5, 3, 7))
    batch = damped_pinv(a, 0.3)
    assert batch.shape == (5, 7, 3)
    for i in range(5):
        np.testing.assert_allclose(damped_pinv(a[i], 0.3), _svd_damped_pinv(a[i], 0.3), atol=1e-12)
        np.testing.assert_array_equal(damped_pinv(a[i], 0.3), batch[i])
    np.testing.assert_allclose(damped_pinv(a[0]), np.linalg.pinv(a[0]), atol=1e-9)  # λ → 0: Moore-Penrose


def test_per_sample_circles_repeat_each_demonstration_s_circle():
    centre, radius = per_sample_circles([np.array([1.0, 2, 3]), np.array([4.0, 5, 6])], [0.1, 0.2], [2, 3])
    np.testing.assert_array_equal(centre, [[1, 2, 3], [1, 2, 3], [4, 5, 6], [4, 5, 6], [4, 5, 6]])
    np.testing.assert_array_equal(radius, [0.1, 0.1, 0.2, 0.2, 0.2])


def test_factored_psi_is_the_dense_psi_and_applies_like_it(robot):
    """Ψ in factors [H, φᵀ ⊗ B]: the dense form is column h + a·n + j = φ_a B[:, j] (built here
    with np.kron), and Ψ b, (PΨ) and the shape agree with the dense matrix."""
    from lwcpl_cli.regressors import PSI, psi_factors

    f = _features(robot, k=5)
    rng = np.random.default_rng(1)
    proj = rng.normal(size=(5, 7, 7))
    for name in PSI:
        fac = psi_factors(name)(f)
        dense = PSI[name](f)
        assert fac.shape == dense.shape
        h = fac.head.shape[2]
        for i in range(5):
            basis = np.eye(7) if fac.basis is None else fac.basis[i]
            np.testing.assert_array_equal(dense[i][:, h:], np.kron(fac.phi[i][None], basis))
            np.testing.assert_array_equal(dense[i][:, :h], fac.head[i])
        b = rng.normal(size=(5, dense.shape[2]))
        np.testing.assert_allclose(fac.apply(b), np.einsum("knp,kp->kn", dense, b), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(fac.project(proj).dense(), proj @ dense, rtol=1e-12, atol=1e-12)
        assert fac.project(None) is fac
