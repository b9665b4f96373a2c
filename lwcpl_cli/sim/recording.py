"""An MCAP recording of a run for Foxglove or any MCAP viewer (ROS 2 CDR messages).

Topics (log time = simulated time from 0, int ns):

- ``/joint_states``        sensor_msgs/msg/JointState   position q, velocity u (the command)
- ``/ft_sensor/wrench``    geometry_msgs/msg/WrenchStamped  wrench on the surface, frame ``lwcpl_tool``
- ``/tool_pose``           geometry_msgs/msg/PoseStamped    tool point and axes, frame ``world``

The file is written beside the target and renamed, like every lwcpl output.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.hdf5 import check_output
from lwcpl_cli.errors import LwcplError

TOPICS = {
    "joint": ("/joint_states", "sensor_msgs/msg/JointState"),
    "wrench": ("/ft_sensor/wrench", "geometry_msgs/msg/WrenchStamped"),
    "pose": ("/tool_pose", "geometry_msgs/msg/PoseStamped"),
}
TOOL_FRAME = "lwcpl_tool"
WORLD_FRAME = "world"


def _msgdef(typename: str) -> str:
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(typename, ros_version=2)
    return str(text)


def _header(t_ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}, "frame_id": frame}


def write_mcap(
    path: str | os.PathLike[str],
    t: NDArray[np.float64],
    joint_names: tuple[str, ...] | list[str],
    q: NDArray[np.float64],
    u: NDArray[np.float64],
    wrench: NDArray[np.float64],
    position: NDArray[np.float64],
    quaternion: NDArray[np.float64],
    *,
    force: bool = False,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write the run (t (K,) s; q, u (K, n); wrench (K, 6); position (K, 3); quaternion (K, 4) xyzw)."""
    out = check_output(path, force)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    os.close(fd)
    try:
        with open(tmp, "wb") as fh:
            _write(fh, t, list(joint_names), q, u, wrench, position, quaternion, metadata or {})
        os.replace(tmp, out)
    except OSError as exc:
        raise LwcplError(f"cannot write {out}: {exc}", path=str(out)) from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
    return out


def _write(fh: Any, t: Any, names: list[str], q: Any, u: Any, w: Any, p: Any, quat: Any, metadata: dict[str, str]) -> None:
    from mcap_ros2.writer import Writer

    writer = Writer(fh)
    schemas = {key: writer.register_msgdef(typ, _msgdef(typ)) for key, (_, typ) in TOPICS.items()}
    for k in range(len(t)):
        t_ns = int(round(float(t[k]) * 1e9))
        for key, msg in _messages(t_ns, names, q[k], u[k], w[k], p[k], quat[k]).items():
            writer.write_message(TOPICS[key][0], schemas[key], msg, log_time=t_ns, publish_time=t_ns, sequence=k)
    if metadata:
        writer.add_metadata("lwcpl.simulation", metadata)
    writer.finish()


def _messages(t_ns: int, names: list[str], q: Any, u: Any, w: Any, p: Any, quat: Any) -> dict[str, dict[str, Any]]:
    x, y, z, qw = (float(v) for v in quat)
    return {
        "joint": {
            "header": _header(t_ns, ""), "name": names, "position": [float(v) for v in q],
            "velocity": [float(v) for v in u], "effort": [],
        },
        "wrench": {
            "header": _header(t_ns, TOOL_FRAME),
            "wrench": {"force": _vec(w[:3]), "torque": _vec(w[3:])},
        },
        "pose": {
            "header": _header(t_ns, WORLD_FRAME),
            "pose": {"position": _vec(p), "orientation": {"x": x, "y": y, "z": z, "w": qw}},
        },
    }


def _vec(v: Any) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}
