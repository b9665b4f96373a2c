"""An MCAP recording of a run as a Foxglove scene (ROS 2 CDR messages).

Topics (log time = simulated time from 0, int ns), see :mod:`lwcpl_cli.sim.scene`:

- ``/joint_states``        sensor_msgs/msg/JointState   position q, velocity u (the command)
- ``/ft_sensor/wrench``    geometry_msgs/msg/WrenchStamped  wrench on the surface, frame ``lwcpl_tool``
- ``/tool_pose``           geometry_msgs/msg/PoseStamped    tool point and axes, frame ``world``
- ``/tf``, ``/tf_static``  tf2_msgs/msg/TFMessage          every link and the tool frame (pinocchio)
- ``/robot_description``   std_msgs/msg/String             the URDF with the sponge and the tool frame
- ``/surface``             visualization_msgs/msg/MarkerArray  the surface as simulated, the wiping circle
- ``/tool_path``, ``/contact_force``  visualization_msgs/msg/Marker  growing path, force arrow (20 Hz)
- ``/alignment_error``     std_msgs/msg/Float64            alignment error, degrees

Metadata record ``lwcpl.simulation``: the metrics and the surface as JSON. The file is
written beside the target and renamed, like every lwcpl output.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.logs.writers import write_ros2_mcap
from lwcpl_cli.robots import TOOL_FRAME
from lwcpl_cli.sim.metrics import alignment_error_deg
from lwcpl_cli.sim.scene import WORLD_FRAME, Motion, circle_marker, circle_points, scene_streams, surface_markers

if TYPE_CHECKING:
    from lwcpl_cli.robots import Robot
    from lwcpl_cli.sim.run import SimulationResult
    from lwcpl_cli.sim.surfaces import Surface

__all__ = ["TOOL_FRAME", "WORLD_FRAME", "wiping_circle", "write_mcap"]


def wiping_circle(surface: Surface, centre: NDArray[np.float64], radius: float, n: int = 72) -> NDArray[np.float64]:
    """(n + 1, 3) points of the commanded circle laid on the surface, 1 mm above it."""
    c = np.asarray(centre, float)
    pts = circle_points(c, radius, surface.normals_at(c[None])[0], n)
    normals = surface.normals_at(pts)
    return pts - (surface.distance(pts) - 0.001)[:, None] * normals


def write_mcap(path: str | os.PathLike[str], result: SimulationResult, robot: Robot, *, force: bool = False,
               metadata: dict[str, str] | None = None) -> Path:
    """Write the :class:`~lwcpl_cli.sim.run.SimulationResult` ``result`` of ``robot`` as a scene."""
    motion = Motion(
        t=result.t, q=result.q, u=result.u, position=result.position, quaternion=result.quaternion,
        rotation=result.rotation, wrench=result.wrench, contact=result.contact,
        alignment_deg=alignment_error_deg(result.rotation, result.position, result.surface),
    )
    markers = surface_markers(result.surface)
    if np.all(np.isfinite(result.centre)):
        markers.append(circle_marker(0, "wiping_circle", wiping_circle(result.surface, result.centre, result.radius)))
    streams = scene_streams(robot, motion, markers=markers, sponge=result.config.sponge)
    meta = {"lwcpl.simulation": metadata} if metadata else None
    return write_ros2_mcap(path, streams, force=force, metadata=meta)
