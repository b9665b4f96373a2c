"""Ingest of real-world logs (issue 11, issue 10 item 4, issue 17 item 4): never invent samples.

Sensor model of the generated logs (fixed before any test was run):
- encoders: white Gaussian noise of 1e-5 rad on every joint position (1e-6 where a test
  needs clean positions beside noisy velocities);
- JointState at 30–1000 Hz, log time = stamp; velocities either absent, the exact derivative
  of the generated motion (a driver that differentiates well), in deg/s (a unit bug), or with
  1e-3 rad/s white noise (a noisy driver);
- recording gaps: no message at all for 1 s, 3 s or 10 s while the robot keeps moving (it lifts
  the tool and comes down elsewhere on the same circle); a short drop of 4 periods is no gap;
- a robot at rest: constant joints plus the encoder noise, with or without a pressing wrench.
The motion is the IK wiping demonstration of ``test_logs_helpers`` (circle of 6 cm on a
horizontal plane at 4 s a lap), made continuous in time by a cubic spline so that every rate
samples the same motion and its exact velocity is known.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import h5py
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from test_logs_helpers import CENTRE, RADIUS, demo_log, iiwa, ik
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset
from lwcpl_cli.demos import Dataset, Demo
from lwcpl_cli.cli.app import app
from lwcpl_cli.errors import LwcplError
from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_logs
from lwcpl_cli.logs.model import JointLog
from lwcpl_cli.logs.writers import write_log

T0 = 1_700_000_000_000_000_000
NAMES = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))
LAP_S, LAPS, GRID = 4.0, 1.5, 100.0
runner = CliRunner()


def run(*args: str):  # type: ignore[no-untyped-def]
    return runner.invoke(app, list(args))


def error_line(result, code: int, *match: str) -> str:  # type: ignore[no-untyped-def]
    """Exactly one error line (warnings may precede it), no traceback."""
    assert result.exit_code == code, result.output
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("lwcpl: error: ")]
    assert len(lines) == 1, result.stderr
    for m in match:
        assert m in lines[0], lines[0]
    return lines[0]


def one_line_error(result, code: int, *match: str) -> str:  # type: ignore[no-untyped-def]
    assert result.exit_code == code, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("lwcpl: error: "), result.stderr
    for m in match:
        assert m in lines[0], lines[0]
    return lines[0]


# ----------------------------------------------------------------- generated motion


def _arc(th0: float, laps: float) -> np.ndarray:
    th = th0 + np.linspace(0, 2 * np.pi * laps, int(laps * LAP_S * GRID), endpoint=False)
    return CENTRE + RADIUS * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])


def _move(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    x = 0.5 - 0.5 * np.cos(np.linspace(0, np.pi, int(s * GRID)))
    return a + np.outer(x, b - a)


@cache
def two_wipes(gap_s: float) -> tuple[CubicSpline, list[tuple[float, float]], tuple[float, float]]:
    """q(t) spline; the two wipes' (start, end) s; the unlogged gap (start, end) s.

    Approach 1 s, wipe A (1.5 laps from angle 0), lift 2 cm, move and come down at angle π
    during the gap, wipe B (1.5 laps), retreat 1 s.
    """
    up = np.array([0.0, 0.0, 0.02])
    a = _arc(0.0, LAPS)
    b = _arc(np.pi, LAPS)
    third = gap_s / 3
    parts = [_move(a[0] + 2 * up, a[0], 1.0), a, _move(a[-1], a[-1] + up, third), _move(a[-1] + up, b[0] + up, third),
             _move(b[0] + up, b[0], third), b, _move(b[-1], b[-1] + 2 * up, 1.0)]
    q = ik(np.concatenate(parts))
    t = np.arange(q.shape[0]) / GRID
    ends = np.cumsum([len(p) for p in parts]) / GRID
    wipes = [(ends[0], ends[1]), (ends[4], ends[5])]
    return CubicSpline(t, q, axis=0), wipes, (ends[1], ends[4])


def wipes_log(rate: float, gap_s: float, *, noise: float = 1e-5, seed: int = 0) -> tuple[JointLog, tuple[int, int]]:
    """The two-wipe log at ``rate`` Hz with nothing logged during the move between the wipes;
    also the (last before, first after) message times of the gap, ns."""
    spline, wipes, (g0, g1) = two_wipes(gap_s)
    t = np.arange(0, spline.x[-1], 1 / rate)
    keep = (t <= g0) | (t >= g1)
    t = t[keep]
    rng = np.random.default_rng(seed)
    q = spline(t) + rng.normal(scale=noise, size=(t.size, 7))
    contact = np.zeros(t.size, bool)
    for a, b in wipes:
        contact |= (t >= a) & (t < b)
    w = np.zeros((t.size, 6))
    w[:, 2] = np.where(contact, 10.0, 0.0) + rng.normal(scale=0.2, size=t.size)
    t_ns = T0 + np.round(t * 1e9).astype(np.int64)
    before, after = t_ns[t <= g0][-1], t_ns[t >= g1][0]
    return JointLog(NAMES, t_ns, q, wrench_t_ns=t_ns.copy(), wrench=w), (int(before), int(after))


# ----------------------------------------------------------------- gaps


@pytest.mark.parametrize(("rate", "gap_s"), [(100.0, 1.0), (1000.0, 3.0), (1000.0, 10.0)])
def test_a_gap_is_never_interpolated_and_both_wipes_are_kept(tmp_path: Path, rate: float, gap_s: float) -> None:
    log, (before, after) = wipes_log(rate, gap_s)
    path = write_log(tmp_path / "two.mcap", log)
    out = tmp_path / "ds.h5"
    r = run("ingest", str(path), "-o", str(out), "--json")
    assert r.exit_code == 0, r.output
    assert "recording gap" in r.stderr and "nothing is interpolated" in r.stderr
    rep = json.loads(r.stdout)["demos"][0]
    assert [(g["start_s"], g["end_s"]) for g in rep["gaps"]] == [pytest.approx(((before - T0) / 1e9, (after - T0) / 1e9), abs=1e-9)]
    d = read_dataset(out).demos[0]
    t_abs = T0 / 1e9 + d.t  # t counts from the first message, which is at T0
    assert not np.any((t_abs > before / 1e9) & (t_abs < after / 1e9)), "a sample was invented inside the gap"
    assert d.segment is not None and sorted(set(d.segment.tolist())) == [0, 1]
    spline, wipes, _ = two_wipes(gap_s)
    for k, (a, b) in enumerate(wipes):  # each wipe's contact part is kept (less the slow ends)
        inside = d.t[d.segment == k]
        assert inside[0] >= a - 0.05 and inside[-1] <= b + 0.05 and inside.size >= 0.85 * (b - a) * GRID
    # the same as ingesting the two sides of the gap as two logs: nothing crosses the gap
    t_log = (log.t_ns - T0) / 1e9
    side = [JointLog(NAMES, log.t_ns[m], log.position[m], wrench_t_ns=log.t_ns[m], wrench=log.wrench[m])  # type: ignore[index]
            for m in (t_log <= (before - T0) / 1e9, t_log >= (after - T0) / 1e9)]
    for k, piece in enumerate(side):
        ref = ingest_logs([write_log(tmp_path / f"side{k}.mcap", piece)], iiwa())[0].demos[0]
        ref_t = (ref.t * 1e9 + piece.t_ns[0] - T0) / 1e9  # the side's own clock starts at its first message
        common, a, b = np.intersect1d(np.round(d.t, 6), np.round(ref_t, 6), return_indices=True)
        assert common.size >= 0.95 * ref.n_samples
        np.testing.assert_allclose(d.u[a], ref.u[b], atol=1e-9)
        np.testing.assert_allclose(d.q[a], ref.q[b], atol=1e-12)
    truth = spline(d.t, 1)  # the exact velocity of the generated motion
    err = np.linalg.norm(d.u - truth, axis=1)
    assert np.median(err) < 0.01 * np.linalg.norm(truth, axis=1).max()
    assert d.circle is not None and abs(d.circle.laps - 2 * LAPS) < 0.1 and abs(d.circle.radius - RADIUS) < 1e-3


def test_segments_longest_keeps_one_wipe(tmp_path: Path) -> None:
    log, _ = wipes_log(100.0, 1.0)
    path = write_log(tmp_path / "two.mcap", log)
    both = ingest_logs([path], iiwa())[0].demos[0]
    one = ingest_logs([path], iiwa(), IngestOptions(segments="longest"))[0].demos[0]
    assert one.segment is not None and set(one.segment.tolist()) == {0}
    assert 0.4 * both.n_samples < one.n_samples < 0.6 * both.n_samples


@pytest.mark.parametrize(("drop_s", "is_gap"), [(0.08, False), (0.15, True)])
def test_a_gap_is_longer_than_five_periods_and_a_tenth_of_a_second(tmp_path: Path, drop_s: float, is_gap: bool) -> None:
    log = demo_log(rate=50.0, wrench=False)
    t = (log.t_ns - T0) / 1e9
    keep = ~((t > 5.0) & (t < 5.0 + drop_s - 1e-6))
    cut = JointLog(NAMES, log.t_ns[keep], log.position[keep])
    rep = ingest_logs([write_log(tmp_path / "d.mcap", cut)], iiwa(), IngestOptions(crop=False, circle=False))[1].demos[0]
    assert rep.gap_s == pytest.approx(0.1)
    assert len(rep.gaps) == (1 if is_gap else 0)


def test_the_gap_threshold_grows_with_the_period(tmp_path: Path) -> None:
    log = demo_log(rate=10.0, wrench=False)  # 5 periods = 0.5 s
    t = (log.t_ns - T0) / 1e9
    keep = ~((t > 4.05) & (t < 4.35))  # 0.4 s without a message: not a gap at 10 Hz
    cut = JointLog(NAMES, log.t_ns[keep], log.position[keep])
    rep = ingest_logs([write_log(tmp_path / "d.mcap", cut)], iiwa(), IngestOptions(crop=False, circle=False))[1].demos[0]
    assert rep.gap_s == pytest.approx(0.5) and rep.gaps == []


def test_a_two_segment_demo_goes_through_estimate_and_fit(tmp_path: Path) -> None:
    log, _ = wipes_log(100.0, 1.0)
    path = write_log(tmp_path / "two.mcap", log)
    assert run("-q", "ingest", str(path), "-o", str(tmp_path / "ds.h5")).exit_code == 0
    r = run("-q", "estimate-constraints", str(tmp_path / "ds.h5"), "-o", str(tmp_path / "cs.h5"))
    assert r.exit_code == 0, r.output
    r = run("-q", "fit", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "p.h5"), "--regressors", "linear")
    assert r.exit_code == 0, r.output


# ----------------------------------------------------------------- rates


def _single(rate: float, noise: float = 1e-5, duration_s: float | None = None) -> JointLog:
    spline, _, _ = two_wipes(1.0)
    t = np.arange(0, duration_s or spline.x[-1], 1 / rate)
    q = spline(t) + np.random.default_rng(1).normal(scale=noise, size=(t.size, 7))
    return JointLog(NAMES, T0 + np.round(t * 1e9).astype(np.int64), q, velocity=spline(t, 1))


@pytest.mark.parametrize(("log_rate", "grid"), [(30.0, 30.0), (48.0, 48.0), (1000.0, 100.0)])
def test_the_log_is_resampled_at_or_below_its_own_rate(tmp_path: Path, log_rate: float, grid: float) -> None:
    path = write_log(tmp_path / "r.mcap", _single(log_rate))
    ds, rep = ingest_logs([path], iiwa(), IngestOptions(crop=False, circle=False))
    d = ds.demos[0]
    assert rep.demos[0].rate_hz == pytest.approx(grid, rel=1e-3) and d.rate_hz == pytest.approx(grid, rel=1e-3)
    assert np.median(np.diff(d.t)) == pytest.approx(1 / grid, rel=1e-3)
    assert d.n_samples <= (d.t[-1] - d.t[0]) * grid + 2
    assert rep.demos[0].warnings == [] or not any("upsamples" in w for w in rep.demos[0].warnings)


def test_upsampling_only_when_asked_and_with_a_warning(tmp_path: Path) -> None:
    path = write_log(tmp_path / "r.mcap", _single(48.0))
    out = tmp_path / "ds.h5"
    r = run("ingest", str(path), "-o", str(out), "--rate", "100", "--no-crop", "--no-circle", "--json")
    assert r.exit_code == 0, r.output
    assert "--rate 100 Hz upsamples joint states logged at 48.0 Hz" in r.stderr
    assert read_dataset(out).demos[0].rate_hz == 100.0


@pytest.mark.parametrize(("rate", "n", "shown"), [(2.0, 4, "2 Hz"), (8.0, 200, "8 Hz")])
def test_a_log_below_the_floor_is_refused(tmp_path: Path, rate: float, n: int, shown: str) -> None:
    log = _single(rate)
    log = JointLog(NAMES, log.t_ns[:n], log.position[:n])
    out = tmp_path / "ds.h5"
    one_line_error(run("ingest", str(write_log(tmp_path / "s.mcap", log)), "-o", str(out)), 2, f"arrive at {shown}", "below the 10 Hz floor")
    assert not out.exists()


# ----------------------------------------------------------------- a robot at rest


def still_log(wrench: bool, noise: float = 1e-5) -> JointLog:
    k = 2000  # 20 s at 100 Hz
    t = T0 + np.arange(k, dtype=np.int64) * 10_000_000
    q0 = np.array([0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0])
    q = q0 + np.random.default_rng(2).normal(scale=noise, size=(k, 7))
    w = None
    if wrench:
        w = np.zeros((k, 6))
        w[:, 2] = 10.0 + np.random.default_rng(3).normal(scale=0.2, size=k)  # pressing, not moving
    return JointLog(NAMES, t, q, wrench_t_ns=t.copy() if wrench else None, wrench=w)


@pytest.mark.parametrize("wrench", [False, True])
def test_a_robot_at_rest_is_refused(tmp_path: Path, wrench: bool) -> None:
    path = write_log(tmp_path / "still.mcap", still_log(wrench))
    out = tmp_path / "ds.h5"
    line = one_line_error(run("ingest", str(path), "-o", str(out)), 6, "the robot does not move", "RMS |u|")
    span = float(line.split("span at most ")[1].split(" rad")[0])
    assert 1e-5 < span < 1e-3  # about 5 σ of the 1e-5 rad encoder noise
    assert not out.exists()


def test_a_moving_robot_with_encoder_noise_is_accepted(tmp_path: Path) -> None:
    r = run("ingest", str(write_log(tmp_path / "m.mcap", demo_log(noise=1e-5))), "-o", str(tmp_path / "ds.h5"))
    assert r.exit_code == 0, r.output


# ----------------------------------------------------------------- --keep-going


def test_keep_going_skips_bad_logs_and_exits_3(tmp_path: Path) -> None:
    good = write_log(tmp_path / "good.mcap", demo_log())
    still = write_log(tmp_path / "still.mcap", still_log(False))
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not a log at all")
    out = tmp_path / "ds.h5"
    one_line_error(run("ingest", str(good), str(still), "-o", str(out)), 6, "still.mcap", "does not move")
    assert not out.exists()
    r = run("ingest", str(good), str(still), str(junk), "-o", str(out), "--keep-going", "--json")
    assert r.exit_code == 3, r.output
    failed = json.loads(r.stdout)["failed"]
    assert [(Path(f["source"]).name, f["exit_code"]) for f in failed] == [("still.mcap", 6), ("junk.mcap", 2)]
    assert "2 of 3 logs failed" in r.stderr
    assert [d.name for d in read_dataset(out).demos] == ["good"]


def test_keep_going_with_every_log_bad_writes_nothing(tmp_path: Path) -> None:
    still = write_log(tmp_path / "still.mcap", still_log(False))
    out = tmp_path / "ds.h5"
    one_line_error(run("ingest", str(still), str(still), "-o", str(out), "--keep-going"), 6, "does not move", "1 other logs failed")
    assert not out.exists()


# ----------------------------------------------------------------- --velocity


Q0 = np.array([0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0])
AMP, OMEGA, PHASE = 0.2, 2 * np.pi / 4.0, np.linspace(0, np.pi, 7)


def _velocity_log(rate: float, velocity: str) -> tuple[JointLog, object]:
    """Smooth joint motion q = q0 + A sin(ωt + φ_j) for 12 s; the exact velocity is known."""
    t = np.arange(0, 12.0, 1 / rate)
    rng = np.random.default_rng(4)

    def exact(tt: np.ndarray) -> np.ndarray:
        return AMP * OMEGA * np.cos(OMEGA * tt[:, None] + PHASE)

    noise = 1e-6 if velocity == "noisy" else 1e-5
    q = Q0 + AMP * np.sin(OMEGA * t[:, None] + PHASE) + rng.normal(scale=noise, size=(t.size, 7))
    v = {"exact": exact(t), "degrees": np.rad2deg(exact(t)), "noisy": exact(t) + rng.normal(scale=1e-3, size=(t.size, 7))}[velocity]
    return JointLog(NAMES, T0 + np.round(t * 1e9).astype(np.int64), q, velocity=v), exact


@pytest.mark.parametrize("fmt", ["mcap-ros2", "bag"])
def test_exact_log_velocities_are_used_and_beat_the_derivative(tmp_path: Path, fmt: str) -> None:
    log, exact = _velocity_log(50.0, "exact")
    path = write_log(tmp_path / ("v.bag" if fmt == "bag" else "v.mcap"), log, format=fmt)
    opts = {"crop": False, "circle": False}
    auto, rep = ingest_logs([path], iiwa(), IngestOptions(**opts))
    pos = ingest_logs([path], iiwa(), IngestOptions(velocity="positions", **opts))[0].demos[0]
    d = auto.demos[0]
    assert rep.demos[0].velocity_source == "log" and d.velocity_source == "log"
    assert rep.demos[0].velocity_agreement is not None and rep.demos[0].velocity_agreement < 0.1
    truth = exact(d.t)  # type: ignore[operator]
    assert np.sqrt(np.mean((d.u - truth) ** 2)) < 0.5 * np.sqrt(np.mean((pos.u - truth) ** 2))
    assert pos.velocity_source == "positions"


def test_velocities_in_the_wrong_unit_are_not_used(tmp_path: Path) -> None:
    log, _ = _velocity_log(100.0, "degrees")
    out = tmp_path / "ds.h5"
    r = run("ingest", str(write_log(tmp_path / "v.mcap", log)), "-o", str(out), "--no-crop", "--no-circle", "--json")
    assert r.exit_code == 0, r.output
    v = json.loads(r.stdout)["demos"][0]["velocity"]
    assert v["source"] == "positions" and v["agreement"] == pytest.approx(180 / np.pi - 1, rel=0.01)
    assert "differentiated the positions instead" in r.stderr
    with h5py.File(out) as f:
        g = f["demos/v"]
        assert g.attrs["velocity_source"] == "positions" and g.attrs["velocity_agreement"] == pytest.approx(v["agreement"])


def test_noisy_log_velocities_lose_to_clean_encoders(tmp_path: Path) -> None:
    log, _ = _velocity_log(100.0, "noisy")
    rep = ingest_logs([write_log(tmp_path / "v.mcap", log)], iiwa(), IngestOptions(crop=False, circle=False))[1].demos[0]
    assert rep.velocity_agreement is not None and rep.velocity_agreement < 0.1  # they agree ...
    assert rep.velocity_source == "positions"  # ... but the derivative of clean positions is better
    assert rep.velocity_noise is not None and rep.velocity_noise[0] > 10 * rep.velocity_noise[1]


def test_velocity_log_needs_velocities(tmp_path: Path) -> None:
    path = write_log(tmp_path / "nv.mcap", demo_log())
    one_line_error(run("ingest", str(path), "-o", str(tmp_path / "ds.h5"), "--velocity", "log"), 2, "--velocity log: the log has no velocities")


# ----------------------------------------------------------------- data loss remembered


def test_data_loss_is_stored_per_demonstration(tmp_path: Path) -> None:
    full = write_log(tmp_path / "full.mcap", demo_log())
    cut = tmp_path / "cut.mcap"
    data = full.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.5)])
    out = tmp_path / "ds.h5"
    r = run("ingest", str(cut), "-o", str(out))
    assert r.exit_code == 3, r.output
    loss = read_dataset(out).demos[0].data_loss
    assert loss is not None and loss["bytes_total"] == int(len(data) * 0.5) and loss["bytes_lost"] > 0
    assert 0 < loss["messages_read"] <= 2 * len(demo_log().t_ns) and "truncated" in loss["message"]
    assert 0 < loss["read_until_s"] < (demo_log().t_ns[-1] - T0) / 1e9
    intact = run("ingest", str(full), "-o", str(tmp_path / "ok.h5"))
    assert intact.exit_code == 0 and read_dataset(tmp_path / "ok.h5").demos[0].data_loss is None
    shown = run("info", str(out), "--json")  # info on the dataset says it too
    assert shown.exit_code == 0, shown.output
    assert json.loads(shown.stdout)["demos"][0]["data_loss"] == loss and "cut comes from a damaged log" in shown.stderr
    assert json.loads(run("info", str(tmp_path / "ok.h5"), "--json").stdout)["demos"][0]["data_loss"] is None


def test_a_later_error_on_a_damaged_log_says_the_loss_first(tmp_path: Path) -> None:
    full = write_log(tmp_path / "full.mcap", demo_log(), compression="none")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.25)])  # a quarter lap left
    line = one_line_error(run("ingest", str(cut), "-o", str(tmp_path / "ds.h5")), 6, "then:", "laps")
    assert line.index("truncated") < line.index("then:") < line.index("laps")


def test_estimate_errors_on_a_damaged_demo_say_the_loss_first() -> None:
    from lwcpl_cli.workflow.steps import estimate_dataset

    robot = iiwa()
    q = np.tile([0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0], (200, 1))
    loss = {"message": "log truncated after byte 1234: read 200 messages"}
    demo = Demo("cut", np.arange(200) / 100.0, q, np.zeros_like(q), data_loss=loss)
    with pytest.raises(LwcplError) as exc:
        estimate_dataset(Dataset([demo], robot.describe()), robot=robot)
    assert str(exc.value).startswith("demo 'cut' comes from a damaged log (log truncated after byte 1234")


# ----------------------------------------------------------------- without circles


def test_circle_and_contact_errors_suggest_the_way_out(tmp_path: Path) -> None:
    log = demo_log(wrench=False)
    one_line_error(run("ingest", str(write_log(tmp_path / "w.mcap", log)), "-o", str(tmp_path / "a.h5"), "--no-crop"), 6, "not planar", "--no-circle")
    log = demo_log()
    assert log.wrench is not None
    log.wrench[:, 2] = -5.0  # the wrong sign convention: never pressing
    one_line_error(run("ingest", str(write_log(tmp_path / "f.mcap", log)), "-o", str(tmp_path / "b.h5")), 6, "no contact", "--no-crop")


def test_linear_regressors_without_circles_learn_a_linear_policy() -> None:
    from lwcpl_cli.locally_weighted import LocallyWeightedPolicy

    rng = np.random.default_rng(5)
    q = rng.uniform(-0.5, 0.5, size=(600, 7))
    m, c = rng.normal(size=(7, 7)), rng.normal(size=7)
    u = q @ m.T + c  # the true policy: linear in q
    pol = LocallyWeightedPolicy(iiwa(), method="dpl", regressors="linear-no-circle", initial_models=1, max_models=1).fit(q, u, None)
    test = rng.uniform(-0.5, 0.5, size=(50, 7))
    np.testing.assert_allclose(pol.predict(test), test @ m.T + c, atol=1e-6)


def test_fit_without_circles(tmp_path: Path) -> None:
    path = write_log(tmp_path / "w.mcap", demo_log())
    assert run("-q", "ingest", str(path), "-o", str(tmp_path / "ds.h5"), "--no-circle").exit_code == 0
    assert run("-q", "estimate-constraints", str(tmp_path / "ds.h5"), "-o", str(tmp_path / "cs.h5")).exit_code == 0
    r = run("fit", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "p.h5"), "--regressors", "linear", "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["regressors"] == "linear-no-circle" and "(xᵀ, 1) ⊗ I" in r.stderr
    error_line(run("fit", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "q.h5")), 6, "no fitted circle", "--regressors linear")
    error_line(run("fit", str(tmp_path / "cs.h5"), "-o", str(tmp_path / "q.h5"), "--regressors", "wiping"), 6, "--regressors linear")


def test_log_velocities_follow_the_joint_names_of_each_message(tmp_path: Path) -> None:
    log, exact = _velocity_log(50.0, "exact")
    order = [6, 2, 0, 5, 3, 1, 4]  # another joint order, and a gripper joint the robot lacks
    grip = np.full((log.position.shape[0], 1), 0.03)
    shuffled = JointLog(tuple(NAMES[i] for i in order) + ("gripper_joint",), log.t_ns,
                        np.hstack([log.position[:, order], grip]), velocity=np.hstack([log.velocity[:, order], 0 * grip]))  # type: ignore[index]
    ds, rep = ingest_logs([write_log(tmp_path / "s.mcap", shuffled)], iiwa(), IngestOptions(crop=False, circle=False))
    d = ds.demos[0]
    assert rep.demos[0].velocity_source == "log" and rep.demos[0].extra_joints == ["gripper_joint"]
    np.testing.assert_allclose(d.u, exact(d.t), atol=2e-3)  # type: ignore[operator]


def test_a_sub_millimetre_circle_is_refused_with_the_way_out(tmp_path: Path) -> None:
    th = np.linspace(0, 4 * np.pi, 800, endpoint=False)
    path = CENTRE + 0.0008 * np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])  # r = 0.8 mm, 2 laps
    q = ik(path) + np.random.default_rng(6).normal(scale=1e-5, size=(800, 7))
    t = T0 + np.arange(800, dtype=np.int64) * 10_000_000
    log = write_log(tmp_path / "tiny.mcap", JointLog(NAMES, t, q))
    one_line_error(run("ingest", str(log), "-o", str(tmp_path / "ds.h5"), "--no-crop"), 6, "circles no more than 0.80 mm", "--no-circle")
