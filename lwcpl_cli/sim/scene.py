"""Foxglove scenes: the robot's TF tree and URDF, the surface, the tool path and the contact force.

:func:`scene_streams` turns a recorded motion (a simulation or a demonstration) into ROS 2
topics that Foxglove's 3-D panel shows as they are (a layout: ``docs/foxglove-layout.json``).
Log time = header stamp, ns.

===================== ===================================== ==========================================
topic                 type                                  content
===================== ===================================== ==========================================
/robot_description    std_msgs/msg/String                   first timestamp: the URDF, meshes as file://
                                                            URIs, the tool frame as a link (and in a
                                                            simulation the sponge pad)
/tf_static            tf2_msgs/msg/TFMessage                first timestamp: the fixed frames (world →
                                                            base link, tip → sponge, locked joints)
/tf                   tf2_msgs/msg/TFMessage                every sample: every link behind a moving
                                                            joint, and the tool frame ``lwcpl_tool``
/joint_states         sensor_msgs/msg/JointState            every sample: q, u
/tool_pose            geometry_msgs/msg/PoseStamped         every sample: tool point and axes, world
/ft_sensor/wrench     geometry_msgs/msg/WrenchStamped       every sample when there is a wrench: the
                                                            wrench on the surface, about the tool
                                                            point, tool axes (frame ``lwcpl_tool``)
/alignment_error      std_msgs/msg/Float64                  every sample when given: degrees
/surface              visualization_msgs/msg/MarkerArray    first timestamp: the surface with its real
                                                            size and pose, the wiping circle, normals
/tool_path            visualization_msgs/msg/Marker         20 Hz: LINE_STRIP of the path so far
                                                            (25 points a second)
/contact_force        visualization_msgs/msg/Marker         20 Hz: ARROW of the force on the tool, from
                                                            the centre of pressure, 1 cm per N; DELETE
                                                            out of contact
===================== ===================================== ==========================================

The per-sample topics are filled into fixed byte layouts with numpy
(:class:`lwcpl_cli.logs.writers.Layout`); the few others are serialised by rosbags.
"""

from __future__ import annotations

import re
import sysconfig
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.geometry import perpendicular_axes
from lwcpl_cli.logs import ros
from lwcpl_cli.logs.writers import Layout, Stream, ros2_layout, ros2_stamp, sentinels, serialize_ros2
from lwcpl_cli.robots import TOOL_FRAME, Robot
from lwcpl_cli.sim.surfaces import quaternion_from_z
from lwcpl_cli.sim.world import PAD_LINK, tool_urdf

Array = NDArray[np.float64]
WORLD_FRAME = "world"
VIEW_HZ = 20.0  # /tool_path and /contact_force
PATH_HZ = 25.0  # points a second in the tool path
FORCE_SCALE = 0.01  # m of arrow per N
CONTACT_FORCE = 0.5  # N: without contact flags, f_z above this counts as contact
PAD_RADIUS = 0.03  # m: the centre of pressure is clipped to the pad

TOPIC = {
    "description": ("/robot_description", "std_msgs/msg/String"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "joint": ("/joint_states", ros.JOINT_STATE),
    "pose": ("/tool_pose", "geometry_msgs/msg/PoseStamped"),
    "wrench": ("/ft_sensor/wrench", ros.WRENCH_STAMPED),
    "alignment": ("/alignment_error", "std_msgs/msg/Float64"),
    "surface": ("/surface", "visualization_msgs/msg/MarkerArray"),
    "path": ("/tool_path", "visualization_msgs/msg/Marker"),
    "force": ("/contact_force", "visualization_msgs/msg/Marker"),
}
MARKER = "visualization_msgs/msg/Marker"
ARROW, CUBE, SPHERE, CYLINDER, LINE_STRIP = 0, 1, 2, 3, 4
ADD, DELETE = 0, 2

SURFACE_RGBA = (0.62, 0.70, 0.80, 0.85)
PLANE_RGBA = (0.62, 0.70, 0.80, 0.45)
CIRCLE_RGBA = (0.1, 0.75, 0.3, 1.0)
PATH_RGBA = (1.0, 0.45, 0.0, 1.0)
FORCE_RGBA = (0.9, 0.1, 0.1, 1.0)
NORMAL_RGBA = (0.2, 0.4, 1.0, 1.0)
ESTIMATE_RGBA = (0.8, 0.1, 0.8, 1.0)


# ---------------------------------------------------------------- the TF tree


@dataclass(frozen=True)
class Edge:
    """One transform of the tree: ``child`` in ``parent`` (pinocchio frame ids; 0 = world)."""

    parent: str
    child: str
    parent_id: int
    child_id: int
    per_step: bool  # on /tf (a moving joint in between, or the tool frame); /tf_static otherwise


def _urdf_parents(robot: Robot) -> dict[str, str]:
    """child link → parent link of every joint of the robot's URDF."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(robot.urdf.read_text())
    return {str(c.get("link")): str(p.get("link")) for j in root.iter("joint")
            if (c := j.find("child")) is not None and (p := j.find("parent")) is not None}


def tf_edges(robot: Robot) -> list[Edge]:
    """Every link (URDF body frame) of the model under its URDF parent link, and the tool frame
    under the tip; a link without a parent hangs from ``world``."""
    import pinocchio as pin

    model = robot.model
    frames = model.frames
    parents = _urdf_parents(robot)
    edges = []
    for fid, f in enumerate(frames):
        if fid == 0 or (f.type != pin.FrameType.BODY and fid != robot.tool_frame_id):
            continue
        name = robot.tip_frame if fid == robot.tool_frame_id else parents.get(f.name)
        p = model.getFrameId(name) if name is not None and model.existFrame(name) else 0
        moving = f.parentJoint != (frames[p].parentJoint if p else 0)
        edges.append(Edge(frames[p].name if p else WORLD_FRAME, f.name, p, fid, moving or fid == robot.tool_frame_id))
    return edges


def edge_transforms(robot: Robot, q: Array, edges: Sequence[Edge]) -> Array:
    """Each edge's child pose in its parent at every row of ``q`` (K, n): (K, E, 7) [t; x y z w]."""
    import pinocchio as pin
    from scipy.spatial.transform import Rotation

    q = np.atleast_2d(np.asarray(q, dtype=float))
    ids = sorted({e.parent_id for e in edges} | {e.child_id for e in edges})
    col = {fid: i for i, fid in enumerate(ids)}
    model, data = robot.model, robot.new_data()
    poses = np.empty((q.shape[0], len(ids), 4, 4))
    oMf = data.oMf
    for k in range(q.shape[0]):
        pin.framesForwardKinematics(model, data, q[k])
        for i, fid in enumerate(ids):
            poses[k, i] = oMf[fid].homogeneous
    parent = poses[:, [col[e.parent_id] for e in edges]]
    child = poses[:, [col[e.child_id] for e in edges]]
    rp_t = np.swapaxes(parent[..., :3, :3], -1, -2)
    rot = rp_t @ child[..., :3, :3]
    trans = np.einsum("keij,kej->kei", rp_t, child[..., :3, 3] - parent[..., :3, 3])
    quat = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat().reshape(*rot.shape[:2], 4)
    return np.concatenate([trans, quat], axis=-1)


# ---------------------------------------------------------------- the robot description


def _package_root(name: str) -> Path:
    return Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / name


def _mesh_uri(filename: str, base: Path) -> str:
    """A mesh reference as a file:// URI Foxglove can load (STL preferred to OBJ)."""
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        path = _package_root(pkg) / rest
        if not path.exists():
            return filename  # leave what cannot be resolved here as it was
    elif "://" in filename:
        return filename
    else:
        path = Path(filename) if Path(filename).is_absolute() else base / filename
    if path.suffix.lower() == ".obj" and path.with_suffix(".stl").exists():
        path = path.with_suffix(".stl")  # viewers read STL everywhere; the OBJ is PyBullet's textured copy
    return path.resolve().as_uri()


def robot_description(robot: Robot, sponge: Any = None) -> str:
    """The URDF as published on /robot_description: the robot's own, meshes as file:// URIs, the
    tool frame as a fixed link ``lwcpl_tool`` on the tip, and with ``sponge`` (a
    :class:`~lwcpl_cli.sim.world.SpongeSpec`) the simulated sponge pad."""
    if sponge is not None:
        text = tool_urdf(robot, sponge)
    else:
        text = robot.urdf.read_text()
    base = robot.urdf.parent
    text = re.sub(r'filename="([^"]+)"', lambda m: f'filename="{_mesh_uri(m.group(1), base)}"', text)
    x, y, z = (float(v) for v in robot.tool_offset)
    tool = (
        f'<link name="{TOOL_FRAME}"/><joint name="{TOOL_FRAME}_joint" type="fixed">'
        f'<parent link="{robot.tip_frame}"/><child link="{TOOL_FRAME}"/>'
        f'<origin xyz="{x!r} {y!r} {z!r}" rpy="0 0 0"/></joint>'
    )
    return text.replace("</robot>", tool + "</robot>")


# ---------------------------------------------------------------- markers


def _types() -> Any:
    return ros.typestore(2).types


def _header(t_ns: int, frame: str) -> Any:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    types = _types()
    return types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame)


def marker(
    t_ns: int,
    ns: str,
    kind: int,
    *,
    mid: int = 0,
    position: Sequence[float] | Array = (0.0, 0.0, 0.0),
    orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
    scale: Sequence[float] = (1.0, 1.0, 1.0),
    rgba: Sequence[float] = (1.0, 1.0, 1.0, 1.0),
    points: Array | None = None,
    action: int = ADD,
    frame: str = WORLD_FRAME,
) -> Any:
    """A visualization_msgs/msg/Marker (rosbags object), world frame unless told."""
    T = _types()
    point, empty = T["geometry_msgs/msg/Point"], np.zeros(0, dtype=np.uint8)
    return T[MARKER](
        header=_header(t_ns, frame), ns=ns, id=mid, type=kind, action=action,
        pose=T["geometry_msgs/msg/Pose"](position=point(*map(float, position)),
                                         orientation=T["geometry_msgs/msg/Quaternion"](*map(float, orientation))),
        scale=T["geometry_msgs/msg/Vector3"](*map(float, scale)),
        color=T["std_msgs/msg/ColorRGBA"](*map(float, rgba)),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[point(*map(float, p)) for p in (points if points is not None else ())], colors=[],
        texture_resource="", texture=T["sensor_msgs/msg/CompressedImage"](header=_header(0, ""), format="", data=empty),
        uv_coordinates=[], text="", mesh_resource="", mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=empty),
        mesh_use_embedded_materials=False,
    )


def surface_markers(surface: Any, t_ns: int = 0) -> list[Any]:
    """The simulated surface as a marker of its PyBullet solid (same size and pose)."""
    prim = surface.primitive()
    kind = {"box": CUBE, "cylinder": CYLINDER, "sphere": SPHERE}[prim.shape]
    return [marker(t_ns, "surface", kind, position=prim.position, orientation=prim.orientation, scale=prim.size,
                   rgba=SURFACE_RGBA)]


def circle_points(centre: Array, radius: float, normal: Array, n: int = 72) -> Array:
    """(n + 1, 3) points of a closed circle in the plane through ``centre`` normal to ``normal``."""
    e1, e2 = perpendicular_axes(np.asarray(normal, float) / np.linalg.norm(normal))
    a = np.linspace(0.0, 2 * np.pi, n + 1)
    return np.asarray(centre, float) + radius * (np.outer(np.cos(a), e1) + np.outer(np.sin(a), e2))


def arrow(t_ns: int, ns: str, start: Array, end: Array, rgba: Sequence[float], *, mid: int = 0, width: float = 0.004) -> Any:
    return marker(t_ns, ns, ARROW, mid=mid, scale=(width, 2 * width, 2.5 * width), rgba=rgba,
                  points=np.array([start, end], dtype=float))


def _line(t_ns: int, ns: str, points: Array, rgba: Sequence[float], width: float = 0.003, mid: int = 0) -> Any:
    return marker(t_ns, ns, LINE_STRIP, mid=mid, scale=(width, 0.0, 0.0), rgba=rgba, points=points)


def circle_marker(t_ns: int, ns: str, points: Array, rgba: Sequence[float] = CIRCLE_RGBA, mid: int = 0) -> Any:
    return _line(t_ns, ns, points, rgba, width=0.002, mid=mid)


def plane_marker(
    t_ns: int, centre: Array, normal: Array, radius: float, *, ns: str = "plane", rgba: Sequence[float] = PLANE_RGBA
) -> Any:
    """A thin translucent disc of ``radius`` standing for a fitted plane."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    return marker(t_ns, ns, CYLINDER, position=centre, orientation=quaternion_from_z(n),
                  scale=(2 * radius, 2 * radius, 0.001), rgba=rgba)


# ---------------------------------------------------------------- the streams


@dataclass
class Motion:
    """What a scene shows. K samples; t (K,) s (≥ 0); q, u (K, n); the tool pose from the model."""

    t: Array
    q: Array
    u: Array
    position: Array  # (K, 3) tool point, world m
    quaternion: Array  # (K, 4) tool axes x, y, z, w
    rotation: Array  # (K, 3, 3) tool axes as columns
    wrench: Array | None = None  # (K, 6) [f; m] on the surface, tool axes
    contact: NDArray[np.bool_] | None = None  # (K,) or None: f_z > CONTACT_FORCE
    alignment_deg: Array | None = None  # (K,)


def _stamps(t: Array) -> NDArray[np.int64]:
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def _every(t: Array, hz: float) -> NDArray[np.intp]:
    """Indices of the samples nearest a clock of ``hz`` from t[0] (and always the last one)."""
    ticks = np.arange(t[0], t[-1], 1.0 / hz)
    idx = np.unique(np.clip(np.searchsorted(t, ticks), 0, len(t) - 1))
    return np.unique(np.r_[idx, len(t) - 1])


def _tf_layout(edges: Sequence[Edge]) -> tuple[Layout, list[Array]]:
    T = _types()
    blocks = [sentinels(7, i) for i in range(len(edges))]
    transforms = [
        T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=ros2_stamp(), frame_id=e.parent), child_frame_id=e.child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](*b[:3]), rotation=T["geometry_msgs/msg/Quaternion"](*b[3:])),
        )
        for e, b in zip(edges, blocks, strict=True)
    ]
    msg = T["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return ros2_layout(msg, "tf2_msgs/msg/TFMessage", blocks), blocks


def _pose_layout() -> Layout:
    T = _types()
    b = sentinels(7, 0)
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](*b[:3]),
                                       orientation=T["geometry_msgs/msg/Quaternion"](*b[3:]))
    msg = T["geometry_msgs/msg/PoseStamped"](header=T["std_msgs/msg/Header"](stamp=ros2_stamp(), frame_id=WORLD_FRAME),
                                             pose=pose)
    return ros2_layout(msg, "geometry_msgs/msg/PoseStamped", [b])


def _float_layout() -> Layout:
    b = sentinels(1, 0)
    return ros2_layout(_types()["std_msgs/msg/Float64"](data=float(b[0])), "std_msgs/msg/Float64", [b])


def _stream(key: str, log_ns: NDArray[np.int64], payloads: Any) -> Stream:
    topic, typename = TOPIC[key]
    return Stream(topic, typename, np.asarray(log_ns, dtype=np.int64), payloads)


def scene_streams(
    robot: Robot,
    motion: Motion,
    *,
    markers: Sequence[Any] = (),
    sponge: Any = None,
) -> list[Stream]:
    """Every topic of the module docstring for ``motion``; ``markers`` go on /surface."""
    t = np.asarray(motion.t, dtype=float)
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)) or t[0] < 0 or np.any(np.diff(t) <= 0):
        raise ValueError("scene times must be finite, non-negative and increasing")  # callers check input
    ns = _stamps(t)
    t0 = ns[:1]
    edges = tf_edges(robot)
    rel = edge_transforms(robot, motion.q, edges)
    moving = [i for i, e in enumerate(edges) if e.per_step]
    fixed = [i for i, e in enumerate(edges) if not e.per_step]
    if sponge is not None:  # the pad link exists in the description only: fix it to the tip
        tip = next(i for i, f in enumerate(robot.model.frames) if f.name == robot.tip_frame)
        edges = [*edges, Edge(robot.tip_frame, PAD_LINK, tip, tip, False)]
        rel = np.concatenate([rel, np.tile([0.0, 0, 0, 0, 0, 0, 1], (len(t), 1, 1))], axis=1)
        fixed.append(len(edges) - 1)

    streams = [_stream("description", t0, [serialize_ros2(_types()["std_msgs/msg/String"](data=robot_description(robot, sponge)),
                                                          "std_msgs/msg/String")])]
    if fixed:
        layout, _ = _tf_layout([edges[i] for i in fixed])
        streams.append(_stream("tf_static", t0, layout.fill(t0, [rel[:1, i] for i in fixed])))
    if markers:
        arr = _types()["visualization_msgs/msg/MarkerArray"](markers=list(markers))
        streams.append(_stream("surface", t0, [serialize_ros2(arr, TOPIC["surface"][1])]))
    layout, _ = _tf_layout([edges[i] for i in moving])
    streams.append(_stream("tf", ns, layout.fill(ns, [rel[:, i] for i in moving])))
    jt = ros.joint_state_template(tuple(robot.joint_names), 2, True)
    streams.append(_stream("joint", ns, jt.fill(ns, [np.asarray(motion.q, float), np.asarray(motion.u, float)])))
    pose = np.hstack([motion.position, motion.quaternion])
    streams.append(_stream("pose", ns, _pose_layout().fill(ns, [pose])))
    if motion.wrench is not None:
        streams.append(_stream("wrench", ns, ros.wrench_template(TOOL_FRAME, 2).fill(ns, [np.asarray(motion.wrench, float)])))
    if motion.alignment_deg is not None:
        streams.append(_stream("alignment", ns, _float_layout().fill(ns, [np.asarray(motion.alignment_deg, float)[:, None]])))
    streams += _view_streams(motion, t, ns)
    return streams


def _view_streams(motion: Motion, t: Array, ns: NDArray[np.int64]) -> list[Stream]:
    """/tool_path (growing) and /contact_force at VIEW_HZ."""
    view = _every(t, VIEW_HZ)
    path_idx = _every(t, PATH_HZ)
    pos = np.asarray(motion.position, float)
    view = view[view > path_idx[0]]  # a line strip needs two points
    paths = []
    for k in view:
        pts = pos[np.r_[path_idx[path_idx < k], k]]
        paths.append(serialize_ros2(_line(int(ns[k]), "tool_path", pts, PATH_RGBA), MARKER))
    streams = [_stream("path", ns[view], paths)]
    if motion.wrench is None:
        return streams
    w = np.asarray(motion.wrench, float)
    touching = motion.contact if motion.contact is not None else w[:, 2] > CONTACT_FORCE
    arrows = []
    for k in view:
        if not touching[k] or w[k, 2] <= 1e-6:
            arrows.append(serialize_ros2(marker(int(ns[k]), "contact_force", ARROW, action=DELETE), MARKER))
            continue
        rot = np.asarray(motion.rotation[k], float)
        cop = np.array([-w[k, 4] / w[k, 2], w[k, 3] / w[k, 2], 0.0])  # m = r × f with r in the pad plane
        norm = np.linalg.norm(cop)
        if norm > PAD_RADIUS:
            cop *= PAD_RADIUS / norm
        start = pos[k] + rot @ cop
        end = start - FORCE_SCALE * (rot @ w[k, :3])  # the surface pushes back on the tool
        arrows.append(serialize_ros2(arrow(int(ns[k]), "contact_force", start, end, FORCE_RGBA), MARKER))
    streams.append(_stream("force", ns[view], arrows))
    return streams
