"""`simulate --mcap` as a Foxglove scene, `simulate --video`, and `lwcpl view` (issue 16)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from lwcpl_cli.artifacts.dataset import read_dataset, write_dataset
from lwcpl_cli.artifacts.hdf5 import provenance
from lwcpl_cli.artifacts.simulation import read_simulation
from lwcpl_cli.cli.app import app
from lwcpl_cli.robots import load_robot
from lwcpl_cli.sim.surfaces import make_surface
from lwcpl_cli.synth.protocol import ProtocolConfig, protocol_dataset

runner = CliRunner()
LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"
IIWA_LINKS = [f"lbr_iiwa_link_{i}" for i in range(8)]


def _cli(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def _decode(path: Path) -> dict[str, list[tuple[int, object]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[tuple[int, object]]] = {}
    with open(path, "rb") as fh:
        for _, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            out.setdefault(channel.topic, []).append((message.log_time, msg))
    return out


def _matrix(tr: object) -> np.ndarray:
    m = np.eye(4)
    r, p = tr.rotation, tr.translation  # type: ignore[attr-defined]
    m[:3, :3] = Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix()
    m[:3, 3] = [p.x, p.y, p.z]
    return m


def _pose_matrix(pose: object) -> np.ndarray:
    m = np.eye(4)
    o, p = pose.orientation, pose.position  # type: ignore[attr-defined]
    m[:3, :3] = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
    m[:3, 3] = [p.x, p.y, p.z]
    return m


def _check_tf_chain(msgs: dict[str, list[tuple[int, object]]], links: list[str]) -> int:
    """Compose world → … → lwcpl_tool from /tf_static + /tf at every /tool_pose time: 1e-9."""
    static = {tf.child_frame_id: (tf.header.frame_id, _matrix(tf.transform)) for _, m in msgs["/tf_static"]
              for tf in m.transforms}  # type: ignore[attr-defined]
    poses = dict(msgs["/tool_pose"])
    checked = 0
    for t, m in msgs["/tf"]:
        tree = dict(static)
        tree.update({tf.child_frame_id: (tf.header.frame_id, _matrix(tf.transform)) for tf in m.transforms})  # type: ignore[attr-defined]
        assert all(tf.header.stamp.sec * 10**9 + tf.header.stamp.nanosec == t for tf in m.transforms)  # type: ignore[attr-defined]
        assert set(links) | {"lwcpl_tool"} <= set(tree)
        frame, pose = "lwcpl_tool", np.eye(4)
        while frame != "world":
            parent, tr = tree[frame]
            pose, frame = tr @ pose, parent
        want = _pose_matrix(poses[t].pose)  # type: ignore[attr-defined]
        assert np.abs(pose - want).max() < 1e-9
        checked += 1
    assert checked == len(poses)
    return checked


# ---------------------------------------------------------------- simulate --mcap / --video


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("scene")
    ds, _ = protocol_dataset(load_robot("iiwa"), ProtocolConfig(orientations=6, configs=10), seed=0)
    write_dataset(d / "dataset.h5", ds, provenance=provenance())
    assert _cli("estimate-constraints", d / "dataset.h5", "-o", d / "constraints.h5", "-q").exit_code == 0
    r = _cli("fit-policy", d / "constraints.h5", "-o", d / "policy.h5", "--width", "2", "--max-models", "60",
             "--regressors", "wiping", "-q")
    assert r.exit_code == 0, r.output
    return d / "policy.h5"


@pytest.fixture(scope="module")
def run(policy: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("run")
    paths = {"sim": d / "sim.h5", "mcap": d / "sim.mcap", "gif": d / "sim.gif"}
    r = _cli("simulate", policy, "--surface", "cylinder", "--radius", "0.4", "--duration", "1.0", "-o", paths["sim"],
             "--mcap", paths["mcap"], "--video", paths["gif"], "--video-fps", "10", "--video-size", "160x120", "-q")
    assert r.exit_code == 0, r.output
    return {**paths, "msgs": _decode(paths["mcap"]), "rec": read_simulation(paths["sim"])}


def test_mcap_tf_tree_gives_the_tool_pose(run: dict) -> None:
    msgs = run["msgs"]
    assert _check_tf_chain(msgs, IIWA_LINKS) == run["rec"].n_steps == 240
    static = {tf.child_frame_id for _, m in msgs["/tf_static"] for tf in m.transforms}
    assert static == {"lbr_iiwa_link_0", "lwcpl_sponge"}  # world → base, tip → pad: fixed frames
    assert len(msgs["/tf_static"]) == 1 and msgs["/tf_static"][0][0] == 0


def test_mcap_keeps_the_recorded_topics(run: dict) -> None:
    msgs, rec = run["msgs"], run["rec"]
    k = rec.n_steps
    for topic in ("/joint_states", "/ft_sensor/wrench", "/tool_pose", "/tf", "/alignment_error"):
        assert len(msgs[topic]) == k, topic
    q = np.array([m.position for _, m in msgs["/joint_states"]])
    assert np.array_equal(q, rec.run["q"])
    fz = np.array([m.wrench.force.z for _, m in msgs["/ft_sensor/wrench"]])
    assert np.array_equal(fz, rec.run["wrench"][:, 2])
    align = np.array([m.data for _, m in msgs["/alignment_error"]])
    assert np.array_equal(align, rec.run["alignment_deg"])
    assert all(m.header.frame_id == "lwcpl_tool" for _, m in msgs["/ft_sensor/wrench"][:3])


def test_robot_description_parses_with_pinocchio(run: dict) -> None:
    import pinocchio as pin

    (t, desc), = run["msgs"]["/robot_description"]
    assert t == 0
    model = pin.buildModelFromXML(desc.data)
    assert [model.names[i] for i in range(1, model.njoints)] == [f"lbr_iiwa_joint_{i}" for i in range(1, 8)]
    assert model.existFrame("lwcpl_tool") and model.existFrame("lwcpl_sponge")
    data, fid = model.createData(), model.getFrameId("lwcpl_tool")
    poses = dict(run["msgs"]["/tool_pose"])
    for t, js in run["msgs"]["/joint_states"][::40]:
        pin.framesForwardKinematics(model, data, np.array(js.position))
        assert np.abs(data.oMf[fid].homogeneous - _pose_matrix(poses[t].pose)).max() < 1e-9
    meshes = re.findall(r'filename="([^"]+)"', desc.data)
    assert meshes and all(m.startswith("file://") and Path(m[len("file://"):]).is_file() for m in meshes)


def _marker_matrix(m: object) -> np.ndarray:
    return _pose_matrix(m.pose)  # type: ignore[attr-defined]


def test_surface_marker_is_the_simulated_cylinder(run: dict) -> None:
    (t, arr), = run["msgs"]["/surface"]
    surf = {m.ns: m for m in arr.markers}
    cyl, rec = surf["surface"], run["rec"].surface
    assert t == 0 and cyl.type == 3 and cyl.header.frame_id == "world"
    assert [cyl.scale.x, cyl.scale.y, cyl.scale.z] == pytest.approx([0.8, 0.8, 1.2])
    m = _marker_matrix(cyl)
    assert np.allclose(m[:3, 2], rec["axis"]) or np.allclose(m[:3, 2], -np.asarray(rec["axis"]))
    apex = np.asarray(rec["apex"]) - m[:3, 3]  # the apex lies on the marker's cylinder
    assert np.linalg.norm(apex - (apex @ m[:3, 2]) * m[:3, 2]) == pytest.approx(0.4, abs=1e-12)
    circle = np.array([[p.x, p.y, p.z] for p in surf["wiping_circle"].points])
    c = run["rec"].circle_centre
    radial = np.linalg.norm(circle - c, axis=1)
    assert radial.min() > 0.045 and radial.max() < 0.055  # the 5 cm circle laid on the surface


@pytest.mark.parametrize("kind", ["flat", "cylinder", "sphere"])
def test_surface_marker_matches_pybullet(robot: object, kind: str) -> None:
    from lwcpl_cli.sim.scene import surface_markers
    from lwcpl_cli.sim.world import World

    s = make_surface(kind, [0.6, 0.05, 0.2], [0.2, -0.3, 1.0], radius=0.35)
    (mk,) = surface_markers(s)
    with World(robot, s) as w:  # type: ignore[arg-type]
        pb = w.pb
        (shape,) = pb.getCollisionShapeData(w.surface_body, -1, physicsClientId=w.client)
        pos, orn = pb.getBasePositionAndOrientation(w.surface_body, physicsClientId=w.client)
    dims = shape[3]
    want_scale = {"flat": dims, "cylinder": (2 * dims[1], 2 * dims[1], dims[0]), "sphere": (2 * dims[0],) * 3}[kind]
    assert mk.type == {"flat": 1, "cylinder": 3, "sphere": 2}[kind]
    assert [mk.scale.x, mk.scale.y, mk.scale.z] == pytest.approx(want_scale, abs=1e-12)
    m = _marker_matrix(mk)
    assert m[:3, 3] == pytest.approx(pos, abs=1e-9)
    assert np.abs(m[:3, :3] - Rotation.from_quat(orn).as_matrix()).max() < 1e-7  # PyBullet keeps float32-ish
    # and the solid's outer face touches the apex along the normal
    top = m[:3, 3] + (m[:3, :3] @ [0, 0, mk.scale.z / 2] if kind == "flat" else mk.scale.x / 2 * s.normal)
    assert top == pytest.approx(s.apex, abs=1e-12)


def test_tool_path_grows_and_the_force_arrow_is_at_the_contact(run: dict) -> None:
    msgs, rec = run["msgs"], run["rec"]
    t_ns = np.round(rec.run["t"] * 1e9).astype(np.int64)
    index = {int(t): i for i, t in enumerate(t_ns)}
    paths = msgs["/tool_path"]
    assert 19 <= len(paths) <= 22  # 20 Hz over 1 s
    counts = [len(m.points) for _, m in paths]
    assert counts == sorted(counts) and counts[-1] >= 24
    for t, m in paths:
        last = m.points[-1]
        assert [last.x, last.y, last.z] == pytest.approx(rec.run["tool_position"][index[t]].tolist(), abs=1e-12)
    arrows = msgs["/contact_force"]
    assert len(arrows) == len(paths)
    shown = 0
    for t, m in arrows:
        k = index[t]
        if not rec.run["contact"][k]:
            assert m.action == 2  # DELETE out of contact
            continue
        start, end = (np.array([p.x, p.y, p.z]) for p in m.points)
        assert np.linalg.norm(start - rec.run["tool_position"][k]) < 0.03
        assert np.linalg.norm(end - start) == pytest.approx(0.01 * np.linalg.norm(rec.run["wrench"][k, :3]), rel=1e-9)
        rot = Rotation.from_quat(rec.run["tool_orientation"][k]).as_matrix()
        assert (end - start) @ rot[:, 2] < 0  # the surface pushes the tool back along −z_T
        shown += 1
    assert shown >= len(arrows) - 3


def test_video_frames_and_size(run: dict) -> None:
    from PIL import Image, ImageSequence

    with Image.open(run["gif"]) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
        assert im.info["duration"] == 100 and im.info["loop"] == 0
    assert len(frames) == 10 and frames[0].shape == (120, 160, 3)  # 1 s at 10 fps: t = 0, 0.1, …, 0.9
    assert np.std(frames[-1]) > 10  # a picture, not a blank frame


def test_mp4_video_frames_and_size(robot: object, tmp_path: Path) -> None:
    import imageio_ffmpeg

    from lwcpl_cli.sim.run import SimulationConfig, simulate
    from lwcpl_cli.sim.video import VideoOptions, write_video

    surface = make_surface("flat", [0.62, 0.0, 0.2])
    result = simulate(robot, None, SimulationConfig(surface=surface, duration=0.5))  # type: ignore[arg-type]
    out = write_video(tmp_path / "v.mp4", result, robot, VideoOptions(fps=12, width=128, height=96))
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(96, 128, 3) for f in reader]
    assert len(frames) == 6 and tuple(meta["size"]) == (128, 96) and meta["fps"] == 12  # t = 0, 1/12, …, 5/12
    assert meta["codec"].startswith("h264") and np.std(frames[-1]) > 10
    assert [p.name for p in tmp_path.iterdir()] == ["v.mp4"]


def test_video_draws_the_tool_path_where_it_is_seen(robot: object) -> None:
    from lwcpl_cli.sim.policy_adapter import CirclePolicy
    from lwcpl_cli.sim.run import Q_HOME, SimulationConfig, simulate
    from lwcpl_cli.sim.video import TRAIL_RGBA, VideoOptions, render_frames

    surface = make_surface("flat", [0.62, 0.0, 0.2])
    result = simulate(robot, CirclePolicy(robot, Q_HOME), SimulationConfig(surface=surface, duration=2.0))  # type: ignore[arg-type]
    opts = dict(fps=2, width=320, height=240, caption=False)
    with_path, without = (list(render_frames(robot, result, VideoOptions(trail=t, **opts)))[-1] for t in (True, False))  # type: ignore[arg-type]
    changed = np.any(with_path != without, axis=-1)
    orange = np.array([int(255 * c) for c in TRAIL_RGBA[:3]])
    assert 30 < changed.sum() < 0.05 * changed.size  # a line, not a smear
    assert np.abs(with_path[changed].astype(int) - orange).max() <= 1  # only the path's colour was drawn
    ys, xs = np.nonzero(changed)
    assert abs(xs.mean() - 160) < 80 and abs(ys.mean() - 120) < 80


def test_mp4_without_the_video_extra_fails_with_an_install_hint(policy: Path, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "imageio_ffmpeg" else real(name, *a))
    r = _cli("simulate", policy, "--duration", "0.5", "--video", tmp_path / "v.mp4", "--mcap", tmp_path / "v.mcap")
    assert r.exit_code == 2
    assert r.output.strip().splitlines() == ["lwcpl: error: --video MP4 needs imageio-ffmpeg, not installed: "
                                             "pip install 'lwcpl[video]'"]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args, code", [
    (["--standoff", "0.2", "--duration", "0.2"], 7),  # the tool never reaches the surface
    (["--video-size", "160x121"], 2),
    (["--video-fps", "0"], 2),
])
def test_failed_simulate_writes_nothing(policy: Path, tmp_path: Path, args: list[str], code: int) -> None:
    r = _cli("simulate", policy, "-o", tmp_path / "a.h5", "--mcap", tmp_path / "a.mcap", "--plot", tmp_path / "a.png",
             "--video", tmp_path / "a.gif", *args)
    assert r.exit_code == code and r.output.startswith("lwcpl: error: ") and len(r.output.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_a_failing_output_removes_the_ones_written_before(robot: object, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lwcpl_cli.errors import OutputError
    from lwcpl_cli.sim import replay
    from lwcpl_cli.sim.replay import write_outputs
    from lwcpl_cli.sim.run import SimulationConfig, simulate

    result = simulate(robot, None, SimulationConfig(surface=make_surface("flat", [0.62, 0.0, 0.2]), duration=0.3))  # type: ignore[arg-type]

    def disk_full(*a: object, **k: object) -> None:
        raise OutputError("cannot write v.gif: no space left on the device; nothing was written")

    monkeypatch.setattr(replay, "write_video", disk_full)  # where write_outputs looks it up
    with pytest.raises(OutputError):
        write_outputs(result, robot, output=tmp_path / "a.h5", mcap=tmp_path / "a.mcap", plot=None, video=tmp_path / "v.gif",
                      force=False, provenance=provenance(), policy_name="p.h5")  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_tf_tree_is_the_urdf_tree_for_a_reduced_model() -> None:
    """The Panda's locked fingers (pinocchio's reduced model) hang from panda_hand, as in its URDF."""
    import xml.etree.ElementTree as ET

    from lwcpl_cli.kinematics import tool_states
    from lwcpl_cli.sim.scene import edge_transforms, tf_edges

    panda = load_robot("panda")
    edges = tf_edges(panda)
    urdf = {j.find("child").get("link"): j.find("parent").get("link") for j in ET.parse(panda.urdf).iter("joint")}
    for e in edges:
        assert e.parent == (panda.tip_frame if e.child == "lwcpl_tool" else urdf.get(e.child, "world")), e
    assert {e.child for e in edges if not e.per_step} >= {"panda_link0", "panda_leftfinger", "panda_rightfinger"}
    q = np.random.default_rng(1).uniform(panda.lower, panda.upper, (4, panda.nq))
    rel, tree = edge_transforms(panda, q, edges), {e.child: (e.parent, i) for i, e in enumerate(edges)}
    want = tool_states(panda, q)
    for k in range(len(q)):
        frame, pose = "lwcpl_tool", np.eye(4)
        while frame != "world":
            parent, i = tree[frame]
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = Rotation.from_quat(rel[k, i, 3:]).as_matrix(), rel[k, i, :3]
            pose, frame = m @ pose, parent
        assert np.abs(pose[:3, 3] - want.position[k]).max() < 1e-12
        assert np.abs(pose[:3, :3] - want.rotation[k]).max() < 1e-12


def test_same_run_gives_the_same_mcap(robot: object, tmp_path: Path) -> None:
    from lwcpl_cli.sim.replay import write_outputs
    from lwcpl_cli.sim.run import SimulationConfig, simulate

    config = SimulationConfig(surface=make_surface("sphere", [0.62, 0.0, 0.2], radius=0.3), duration=0.4)
    for name in ("a.mcap", "b.mcap"):
        write_outputs(simulate(robot, None, config), robot, output=None, mcap=tmp_path / name, plot=None,  # type: ignore[arg-type]
                      force=False, provenance=provenance(), policy_name="none")
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()


def test_layout_shows_topics_the_mcap_has(run: dict) -> None:
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert {k.split("!")[0] for k in panels} == {"3D", "Plot"}
    plotted = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert "/ft_sensor/wrench.wrench.force.z" in plotted and "/alignment_error.data" in plotted
    shown = [t for cfg in panels.values() for t in cfg.get("topics", {})] + [p.split(".")[0] for p in plotted]
    assert set(shown) <= set(run["msgs"])
    assert layout["layout"]["first"] in panels


# ---------------------------------------------------------------- lwcpl view


def _view_checks(msgs: dict, circle: object) -> dict[str, object]:
    _check_tf_chain(msgs, IIWA_LINKS)
    (_, arr), = msgs["/surface"]
    marks = {m.ns: m for m in arr.markers}
    pts = np.array([[p.x, p.y, p.z] for p in marks["fitted_circle"].points])
    n = np.asarray(circle.normal) / np.linalg.norm(circle.normal)  # type: ignore[attr-defined]
    assert np.linalg.norm(pts - circle.centre, axis=1) == pytest.approx(circle.radius, abs=1e-12)  # type: ignore[attr-defined]
    assert np.abs((pts - circle.centre) @ n).max() < 1e-12  # type: ignore[attr-defined]
    a, b = (np.array([p.x, p.y, p.z]) for p in marks["circle_normal"].points)
    assert abs(abs((b - a) @ n) - 0.1) < 1e-12 and a == pytest.approx(circle.centre)  # type: ignore[attr-defined]
    assert marks["plane"].scale.x == pytest.approx(4 * circle.radius)  # type: ignore[attr-defined]
    return marks


def test_view_dataset_demo(dataset_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "demo.mcap"
    r = _cli("view", dataset_file, "-o", out, "--demo", "surface_03", "--json")
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert report["demo"] == "surface_03" and report["constraint_normal"] is None
    demo = read_dataset(dataset_file).demo("surface_03")
    msgs = _decode(out)
    marks = _view_checks(msgs, demo.circle)
    assert "constraint_normal" not in marks
    assert len(msgs["/joint_states"]) == demo.n_samples and "/ft_sensor/wrench" not in msgs
    assert np.array_equal(np.array([m.position for _, m in msgs["/joint_states"]]), demo.q)
    # the circle normal points away from the side the tool presses on
    (_, pose) = msgs["/tool_pose"][0]
    z = _pose_matrix(pose.pose)[:3, 2]
    a, b = (np.array([p.x, p.y, p.z]) for p in marks["circle_normal"].points)
    assert (b - a) @ z < 0


def _arrow(marks: dict, ns: str) -> tuple[np.ndarray, np.ndarray]:
    a, b = (np.array([p.x, p.y, p.z]) for p in marks[ns].points)
    return a, b - a


def test_view_constraints_draws_the_estimated_normal(dataset_file: Path, tmp_path: Path) -> None:
    import h5py

    cons = tmp_path / "constraints.h5"
    assert _cli("estimate-constraints", dataset_file, "-o", cons, "-q", "--model", "surface").exit_code == 0
    circle = read_dataset(dataset_file).demo("surface_01").circle
    with h5py.File(cons, "r") as f:
        n_hat = np.asarray(f["demos/surface_01"].attrs["surface_normal"], float)
        d_hat = float(f["demos/surface_01"].attrs["surface_offset"])
    r = _cli("view", cons, "-o", tmp_path / "a.mcap", "--demo", "surface_01", "--json")
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert report["constraint_normal_from"] == "surface_normal" and report["model"] == "surface"
    marks = _view_checks(_decode(tmp_path / "a.mcap"), circle)
    start, vec = _arrow(marks, "constraint_normal")
    assert np.linalg.norm(vec) == pytest.approx(0.1) and abs(vec @ n_hat) == pytest.approx(0.1, abs=1e-12)
    assert start @ n_hat == pytest.approx(d_hat, abs=1e-12)  # drawn on the estimated plane n̂·x = d̂
    assert vec @ _arrow(marks, "circle_normal")[1] > 0  # turned outward like the circle's normal
    assert "constraint_plane" in marks
    # a demo's own `normal` attribute, when the artifact gains one, is drawn instead (any sign: outward)
    estimated = np.array([0.1, -0.2, 1.0]) / np.linalg.norm([0.1, -0.2, 1.0])
    with h5py.File(cons, "r+") as f:
        f["demos/surface_01"].attrs["normal"] = -estimated
    r = _cli("view", cons, "-o", tmp_path / "b.mcap", "--demo", "surface_01", "--json")
    assert r.exit_code == 0, r.output
    assert np.allclose(json.loads(r.stdout)["constraint_normal"], -estimated)
    marks = _view_checks(_decode(tmp_path / "b.mcap"), circle)
    start, vec = _arrow(marks, "constraint_normal")
    assert np.allclose(np.abs(vec @ estimated), 0.1) and start == pytest.approx(circle.centre)
    assert vec @ _arrow(marks, "circle_normal")[1] > 0
    assert "constraint_plane" not in marks  # no offset recorded with a bare normal


def test_view_closed_form_constraints_has_no_estimated_normal(dataset_file: Path, tmp_path: Path) -> None:
    cons = tmp_path / "constraints.h5"
    assert _cli("estimate-constraints", dataset_file, "-o", cons, "-q", "--model", "closed-form").exit_code == 0
    r = _cli("view", cons, "-o", tmp_path / "a.mcap", "--json")
    assert r.exit_code == 0, r.output
    marks = _view_checks(_decode(tmp_path / "a.mcap"), read_dataset(dataset_file).demos[0].circle)
    assert json.loads(r.stdout)["constraint_normal"] is None  # the surface model was not fitted: n̂ is NaN
    assert "constraint_normal" not in marks and "constraint_plane" not in marks


def test_view_errors_write_nothing(dataset_file: Path, policy: Path, tmp_path: Path) -> None:
    out = tmp_path / "v.mcap"
    for args, code, text in [
        ([dataset_file, "--demo", "nope"], 2, "no demonstration 'nope'"),
        ([policy], 4, "lwcpl view reads a dataset or constraints artifact"),
        ([tmp_path / "missing.h5"], 2, "not found"),
    ]:
        r = _cli("view", *args, "-o", out)
        assert r.exit_code == code, r.output
        assert r.output.startswith("lwcpl: error: ") and text in r.output and len(r.output.strip().splitlines()) == 1
        assert not out.exists()
    assert not any(p.name.startswith(".v.mcap") for p in tmp_path.iterdir())
    out.write_bytes(b"keep")
    r = _cli("view", dataset_file, "-o", out)
    assert r.exit_code == 5 and out.read_bytes() == b"keep"
