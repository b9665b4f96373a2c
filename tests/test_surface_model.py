"""The surface model (eq. 25 fitted directly), the model choice of `auto`, and "no constraint"."""

import json

import numpy as np
import pytest
from _truth import free_motion, rot_rp, surface_demo
from typer.testing import CliRunner

from lwcpl_cli import findings as fd
from lwcpl_cli.artifacts.constraints import read_constraints, write_constraints
from lwcpl_cli.artifacts.dataset import write_dataset
from lwcpl_cli.demos import Circle, Dataset, Demo
from lwcpl_cli.cli.app import app
from lwcpl_cli.cli.common import cli_message
from lwcpl_cli.constraint_models import estimate
from lwcpl_cli.constraints import split_with
from lwcpl_cli.errors import UsageError
from lwcpl_cli.findings import codes, has
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.workflow.steps import estimate_dataset
from lwcpl_cli.regressors import constraint_regressors, h_transpose
from lwcpl_cli.surface_model import angle_deg
from lwcpl_cli.synth.protocol import ProtocolConfig, observe, simulate_protocol
from lwcpl_cli.synth.surface import task_jacobian

PROV = {"command": "test", "inputs": "[]", "seed": 0, "lwcpl_version": "test"}


@pytest.fixture(scope="module")
def protocol_truth(robot):
    return simulate_protocol(robot, ProtocolConfig(orientations=4, configs=8), seed=3)


@pytest.mark.parametrize("model", ["surface", "auto"])
def test_noise_free_surface_model_is_exact(robot, truth_demos, model):
    for d in truth_demos:
        est = estimate(robot, d.q, d.u, model=model)
        assert est.model == "surface" and est.rank == 3 and est.warnings == []
        assert np.abs(est.N - d.N).max() < 1e-9
        assert np.abs(est.ns_u - d.ns).max() < 1e-9
        assert angle_deg(est.surface.normal, d.normal) < 1e-7


def test_surface_rows_are_eq25_for_the_estimated_normal(robot, truth_demos):
    """Ã from the stored W equals A(n̂) computed independently (synth.surface), up to row scale."""
    d = truth_demos[3]
    est = estimate(robot, d.q, d.u, model="surface")
    states = tool_states(robot, d.q)
    a_indep = task_jacobian(states, est.surface.normal)
    w_a = est.surface.fit.W[:, :9]
    phi_a, phi_b = constraint_regressors(states, d.q)
    a_ours = np.einsum("sa,kan->ksn", w_a, phi_a)
    np.testing.assert_allclose(a_ours, a_indep, atol=1e-12)
    # W H_k = A u_k − b_k with b the restricted family's b_r = k_r e_r + c_r
    h = h_transpose(phi_a, d.u, phi_b)
    np.testing.assert_allclose(h @ est.surface.fit.W.T, 0.0, atol=1e-10)


def test_restricted_gains_are_the_true_task_gains(robot, truth_demos):
    """The data follow b = −Kp e with Kp = 5 and e = [n·(t − p), n·x, n·y]: the restricted
    family's gains are −5 and its offsets 5 n·p, 0, 0."""
    d = truth_demos[1]
    est = estimate(robot, d.q, d.u, model="surface")
    surf = est.surface
    assert surf.family == "restricted"
    coef = surf.fit.coef  # b_r = coef_r0 e_r(n̂) + coef_r1; the gain does not depend on the sign of n̂
    np.testing.assert_allclose(coef[:, 0], -5.0, atol=1e-9)
    point = tool_states(robot, np.array([[0.0, 0.7, 0.0, -1.4, 0.0, 1.0, 0.0]])).position[0]  # p of _truth
    np.testing.assert_allclose(coef[0, 1], 5.0 * float(surf.normal @ point), atol=1e-9)
    np.testing.assert_allclose(coef[1:, 1], 0.0, atol=1e-9)
    assert surf.offset == pytest.approx(float(surf.normal @ point), abs=0.02)  # the tool point's plane


def test_projector_is_symmetric_idempotent_and_invariant_to_mixing(robot, truth_demos):
    d = truth_demos[0]
    est = estimate(robot, d.q, d.u, model="surface")
    n = est.N
    np.testing.assert_allclose(n, np.swapaxes(n, 1, 2), atol=1e-12)
    np.testing.assert_allclose(n @ n, n, atol=1e-12)
    phi_a, phi_b = constraint_regressors(tool_states(robot, d.q), d.q)
    mix = np.random.default_rng(1).normal(size=(3, 3)) * np.array([1e-3, 1.0, 1e3])
    np.testing.assert_allclose(split_with(mix @ est.W, phi_a, phi_b, d.u, est.diagnosis).N, n, atol=1e-9)


def test_surface_model_survives_task_noise_that_breaks_the_closed_form(robot, protocol_truth):
    """20 % noise on ts and ns (the benchmark's noise model): the closed form loses Ñ, the surface model keeps it."""
    ds = observe(protocol_truth, 0.2, seed=3)
    cf = [float(np.abs(estimate(robot, d.q, d.u, model="closed-form").N - protocol_truth.demos[d.name].N).max())
          for d in ds.demos]
    auto = [estimate(robot, d.q, d.u) for d in ds.demos]
    err = [float(np.abs(e.N - protocol_truth.demos[d.name].N).max()) for e, d in zip(auto, ds.demos, strict=True)]
    assert np.median(cf) > 0.1
    assert np.median(err) < 1e-2
    assert all(e.model == "surface" for e in auto)


def test_auto_keeps_the_closed_form_when_the_data_are_not_eq25(robot):
    """The tool is aligned with one normal and keeps its distance along another (30° apart):
    a task in the closed form's span, not in eq. 25's. auto keeps the exact closed form and says why."""
    rng = np.random.default_rng(4)
    d = surface_demo(robot, 0.2, -0.1, rng, n_traj=4, distance_normal=rot_rp(0.2 + 0.5, -0.1) @ np.array([0, 0, 1.0]))
    est = estimate(robot, d.q, d.u)
    assert est.model == "closed-form"
    assert np.abs(est.N - d.N).max() < 1e-9
    assert any("do not follow the flat-surface model" in w for w in est.warnings)
    assert est.checks["cv_ratio"] > 3.0
    forced = estimate(robot, d.q, d.u, model="surface")
    assert np.abs(forced.N - d.N).max() > 0.01  # the surface model cannot represent it


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_motion_is_no_constraint(robot, seed):
    q, u = free_motion(seed)
    est = estimate(robot, q, u)
    assert est.rank == 0 and est.model == "none"
    np.testing.assert_array_equal(est.N, np.broadcast_to(np.eye(7), est.N.shape))
    np.testing.assert_array_equal(est.ns_u, u)
    assert est.A.shape == (len(q), 0, 7)
    assert codes(est.warnings) == [fd.NO_CONSTRAINT] and "no gap in the spectrum of H" in est.warnings[0]


def test_rank_zero_given_and_rank_checks(robot, truth_demos):
    d = truth_demos[0]
    est = estimate(robot, d.q, d.u, rank=0)
    assert est.rank == 0 and est.warnings == ["no constraint: --rank 0 was given; the demonstration is free motion (rank 0, Ñ = I)"]
    with pytest.raises(UsageError, match=r"^model surface fits the flat task's 3 constraints; rank 2 needs model closed-form$") as exc:
        estimate(robot, d.q, d.u, rank=2, model="surface")
    # what the CLI prints: each parameter the message names as its flag
    assert cli_message(str(exc.value), exc.value.params) == (
        "--model surface fits the flat task's 3 constraints; --rank 2 needs --model closed-form")
    with pytest.raises(UsageError, match=r"^unknown constraint model 'svd'; expected one of auto, closed-form, surface$"):
        estimate(robot, d.q, d.u, model="svd")
    assert estimate(robot, d.q, d.u, rank=2).model == "closed-form"


def _dataset(robot, demos):
    out = []
    for i, (q, u, circle) in enumerate(demos):
        t = np.arange(len(q)) * 0.02
        out.append(Demo(name=f"d{i}", t=t, q=q, u=u, circle=circle, source="synthetic", rate_hz=50.0))
    return Dataset(demos=out, robot=robot.describe())


def test_artifact_round_trip_keeps_model_normal_and_rank_zero(robot, truth_demos, tmp_path):
    d = truth_demos[0]
    q0, u0 = free_motion(5)
    circle = Circle(centre=d.centre, radius=d.radius, normal=d.normal)
    cs = estimate_dataset(_dataset(robot, [(d.q, d.u, circle), (q0, u0, None)]), robot=robot)
    path = tmp_path / "cs.h5"
    write_constraints(path, cs, provenance=PROV)
    back = read_constraints(path)
    assert back.model == "auto"
    for a, b in zip(cs.demos, back.demos, strict=True):
        ea, eb = a.estimate, b.estimate
        assert (ea.model, ea.rank, ea.choice) == (eb.model, eb.rank, eb.choice)
        np.testing.assert_array_equal(ea.N, eb.N)
        np.testing.assert_array_equal(ea.W, eb.W)
        assert json.dumps(eb.checks, allow_nan=False)  # stored checks are valid JSON
    s_a, s_b = cs.demos[0].estimate.surface, back.demos[0].estimate.surface
    np.testing.assert_array_equal(s_a.normal, s_b.normal)
    np.testing.assert_array_equal(s_a.fit.coef, s_b.fit.coef)
    assert (s_a.family, s_a.offset) == (s_b.family, s_b.offset)
    assert back.demos[0].estimate.closed_form_W.shape == (3, 19)
    assert back.demos[1].estimate.rank == 0 and back.demos[1].estimate.W.shape == (0, 19)


def test_cli_model_option_json_and_errors(robot, truth_demos, tmp_path):
    d = truth_demos[2]
    circle = Circle(centre=d.centre, radius=d.radius, normal=d.normal)
    ds_path = tmp_path / "ds.h5"
    write_dataset(ds_path, _dataset(robot, [(d.q, d.u, circle)]), provenance=PROV)
    runner = CliRunner()
    res = runner.invoke(app, ["estimate-constraints", str(ds_path), "-o", str(tmp_path / "cs.h5"), "--json"])
    assert res.exit_code == 0, res.output
    row = json.loads(res.stdout)["demos"][0]
    assert row["model"] == "surface" and row["surface_family"] == "restricted"
    assert row["normal_vs_circle_deg"] < 1e-6
    # piped (not a terminal), the table is not cut to 80 columns: every column of the row is whole
    res = runner.invoke(app, ["estimate-constraints", str(ds_path), "-o", str(tmp_path / "t.h5")])
    assert res.exit_code == 0
    line = next(x for x in res.stdout.splitlines() if "d0" in x)
    assert "surface" in line and "restricted" in line and "0.00°" in line and "…" not in line
    res = runner.invoke(app, ["estimate-constraints", str(ds_path), "-o", str(tmp_path / "x.h5"), "--model", "svd"])
    assert res.exit_code == 2
    assert res.stderr.strip() == "lwcpl: error: unknown constraint model 'svd'; expected one of auto, closed-form, surface"
    assert not (tmp_path / "x.h5").exists()
    res = runner.invoke(app, ["estimate-constraints", str(ds_path), "-o", str(tmp_path / "y.h5"), "--model", "surface",
                              "--rank", "1"])
    assert res.exit_code == 2 and "needs --model closed-form" in res.stderr
    res = runner.invoke(app, ["estimate-constraints", str(ds_path), "-o", str(tmp_path / "z.h5"), "--rank", "0", "--json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["demos"][0]["rank"] == 0


def test_fit_says_what_it_does_with_free_motion(robot, truth_demos):
    """A rank-0 demonstration is learned as unconstrained data, and fit says so."""
    from lwcpl_cli.workflow.steps import fit_policy

    d = truth_demos[0]
    q0, u0 = free_motion(6, samples=600, rate=50.0)
    circle = Circle(centre=d.centre, radius=d.radius, normal=d.normal)
    cs = estimate_dataset(_dataset(robot, [(d.q, d.u, circle), (q0, u0, circle)]), robot=robot)
    assert [x.estimate.rank for x in cs.demos] == [3, 0]
    with pytest.warns(UserWarning, match=r"1 of 2 training demonstrations have no constraint \(d1: rank 0, Ñ = I\); "
                                         r"their actions are learned as the unconstrained policy itself"):
        fit_policy(cs, robot=robot, regressors="linear", width=3.0, max_models=60)


def test_pipeline_model_option(tmp_path):
    """`pipeline --model closed-form` is the paper's estimator on every demonstration."""
    from pathlib import Path

    logs = Path(__file__).resolve().parents[1] / "sample_logs"
    res = CliRunner().invoke(app, ["-q", "pipeline", *map(str, sorted(logs.glob("wipe_0[1-3].mcap"))), "--out",
                                   str(tmp_path / "run"), "--model", "closed-form", "--no-simulate", "--no-gif"])
    assert res.exit_code == 0, res.output
    cs = read_constraints(tmp_path / "run" / "constraints.h5")
    assert cs.model == "closed-form" and {d.estimate.model for d in cs.demos} == {"closed-form"}
    res = CliRunner().invoke(app, ["pipeline", str(logs), "--out", str(tmp_path / "bad"), "--model", "pca"])
    assert res.exit_code == 2 and "unknown constraint model 'pca'" in res.stderr
    assert not (tmp_path / "bad").exists()


def test_estimate_names_the_dataset_when_its_robot_is_wrong(robot, truth_demos, tmp_path):
    d = truth_demos[0]
    ds = _dataset(robot, [(d.q, d.u, None)])
    ds.robot = {**ds.robot, "robot": "r2d2"}
    path = tmp_path / "ds.h5"
    write_dataset(path, ds, provenance=PROV)
    res = CliRunner().invoke(app, ["estimate-constraints", str(path), "-o", str(tmp_path / "cs.h5")])
    assert res.exit_code == 4
    assert res.stderr.startswith(f"lwcpl: error: {path}") and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "cs.h5").exists()


def test_pipeline_takes_the_ingest_robot_and_estimate_options(tmp_path):
    """The options of ingest and estimate-constraints mean the same in pipeline (declared once)."""
    from pathlib import Path

    from lwcpl_cli.artifacts.dataset import read_dataset

    logs = sorted((Path(__file__).resolve().parents[1] / "sample_logs").glob("wipe_0[1-3].mcap"))
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["-q", "pipeline", *map(str, logs), "--out", str(run), "--smooth", "0",
                                   "--velocity", "positions", "--trim", "0", "--no-simulate", "--no-gif"])
    assert res.exit_code == 0, res.output
    ds = read_dataset(run / "dataset.h5")
    single = tmp_path / "single.h5"
    assert CliRunner().invoke(app, ["-q", "ingest", *map(str, logs), "-o", str(single), "--smooth", "0",
                                    "--velocity", "positions"]).exit_code == 0
    for a, b in zip(ds.demos, read_dataset(single).demos, strict=True):
        np.testing.assert_array_equal(a.u, b.u)
    assert all(d.estimate.trimmed == 0 for d in read_constraints(run / "constraints.h5").demos)
    for bad, msg in ((["--smooth", "nan"], "--smooth"), (["--trim", "0.7"], "--trim must be in [0, 0.5), got 0.7"),
                     (["--velocity", "guess"], "--velocity")):
        res = CliRunner().invoke(app, ["pipeline", *map(str, logs), "--out", str(tmp_path / "bad"), *bad])
        assert res.exit_code == 2 and msg in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
        assert not (tmp_path / "bad").exists()


def test_the_least_squares_minimum_far_from_the_truth_is_not_kept(robot):
    """15 % noise, 300 samples: the restricted family's least-squares minimum is a normal ~80°
    from the truth (task noise costs the true normal its whole energy; a normal along the surface
    sees none of it), but its rows explain little of their own motion: the fit keeps the basin
    at the truth, whose P-controllers explain most of theirs."""
    from lwcpl_cli.constraints import r_factor
    from lwcpl_cli.surface_model import RestrictedProblem, _polish, fibonacci_hemisphere, row_weights

    truth = simulate_protocol(robot, ProtocolConfig(orientations=12), seed=102)
    t = truth.demos["orient_11"]
    d = observe(truth, 0.15, seed=102).demo("orient_11")
    est = estimate(robot, d.q, d.u)
    assert est.model == "surface" and np.abs(est.N - t.N).max() < 1e-2 and not est.diagnosis.undetermined
    states = tool_states(robot, d.q)
    phi_a, phi_b = constraint_regressors(states, d.q, "flat")
    r = r_factor(h_transpose(phi_a, d.u, phi_b))
    problem = RestrictedProblem(r, row_weights(r))
    grid = fibonacci_hemisphere(4000)
    far = grid[[angle_deg(g, t.surface_normal) > 60 for g in grid]]
    rival, rival_cost = _polish(problem, far[np.argmin(problem.cost(far))])
    # the premise: a normal ~80° off costs less than the true one in least squares
    assert angle_deg(rival, t.surface_normal) > 60
    near, near_cost = _polish(problem, t.surface_normal)
    assert angle_deg(near, t.surface_normal) < 2 and rival_cost < near_cost
    assert problem.unexplained(est.surface.normal) < problem.unexplained(far).min()


def test_a_rival_normal_is_flagged(robot):
    """15 % noise, 300 samples: a second basin more than 10° away explains the data nearly as
    well (unexplained share within 1.5×): the estimate is ambiguous, and it is off."""
    truth = simulate_protocol(robot, ProtocolConfig(orientations=12), seed=101)
    d = observe(truth, 0.15, seed=101).demo("orient_06")
    est = estimate(robot, d.q, d.u)
    assert est.diagnosis.undetermined and est.diagnosis.ambiguous and est.surface.fit.rival < 1.5
    assert has(est.warnings, fd.AMBIGUOUS)
    assert np.abs(est.N - truth.demos["orient_06"].N).max() > 0.05
    # its other normals for the consistency step: the rival basin among them, each > 2° away
    from lwcpl_cli.constraint_models import kept_alternatives
    from lwcpl_cli.surface_model import SAME_DEG
    rival = est.surface.fit.rival_normal
    assert rival is not None and angle_deg(rival, est.surface.normal) > 10
    alts = kept_alternatives(est)
    assert any(angle_deg(a, rival) < 1e-9 for a in alts)
    assert all(angle_deg(a, est.surface.normal) > SAME_DEG for a in alts)
    assert all(angle_deg(a, b) > SAME_DEG for i, a in enumerate(alts) for b in alts[:i])
    clean = observe(truth, 0.05, seed=102).demo("orient_00")
    ok = estimate(robot, clean.q, clean.u)
    assert not ok.diagnosis.undetermined and np.abs(ok.N - truth.demos["orient_00"].N).max() < 1e-2

def test_noisy_constrained_motion_is_not_called_free(robot):
    """20 % protocol noise, 450 samples: H's spectrum has no gap (the closed form cannot tell),
    and by least squares the true normal's residual was 0.57 of a typical direction's (task noise
    costs it its whole energy), which passed for free motion. By the unexplained share the
    normal still explains the motion: rank 3, the right normal."""
    from lwcpl_cli.bench.trials import trial_seed
    from lwcpl_cli.constraint_models import FREE_CONTRAST, FREE_GAP

    seed = trial_seed(0, 26, 1012)  # the benchmark's Fig. 3 trial 26
    truth = simulate_protocol(robot, ProtocolConfig(orientations=12), seed=seed)
    d = observe(truth, 0.2, seed=seed).demo("orient_00")
    est = estimate(robot, d.q, d.u)
    assert est.checks["gap_ratio"] < FREE_GAP  # the premise
    assert est.rank == 3 and est.model == "surface" and est.surface.family == "restricted"
    assert est.surface.contrast < FREE_CONTRAST["restricted"]
    assert np.abs(est.N - truth.demos["orient_00"].N).max() < 0.05
    assert angle_deg(est.surface.normal, truth.demos["orient_00"].surface_normal) < 2


def test_alternative_normals_leave_out_the_estimate_and_repeats():
    from lwcpl_cli.constraint_models import alternative_normals
    from lwcpl_cli.surface_model import SurfaceFit

    n = np.array([0.0, 0.0, 1.0])
    tilt = lambda deg: np.array([np.sin(np.radians(deg)), 0.0, np.cos(np.radians(deg))])  # noqa: E731
    fit = SurfaceFit("restricted", n, np.zeros((3, 2)), 0.0, np.zeros((3, 19)),
                     halves_normals=(tilt(1.0), tilt(80.0)), rival_normal=-tilt(81.0))
    alts = alternative_normals(fit)  # the half 1° off is the estimate; the rival 1° from the other half is that half
    assert len(alts) == 1 and angle_deg(alts[0], tilt(80.0)) < 1e-12
    fit.rival_normal = tilt(40.0)
    assert [round(angle_deg(a, n)) for a in alternative_normals(fit)] == [80, 40]
    fit.halves_normals, fit.rival_normal = None, None
    assert alternative_normals(fit) == []
