"""``lwcpl view``: one demonstration of a dataset or constraints artifact as a Foxglove scene.

The scene has the topics of :mod:`lwcpl_cli.sim.scene` (robot description, TF tree, joint
states, tool pose, growing tool path, the wrench and the contact-force arrow when the
demonstration has a wrench) and on ``/surface``:

- ``plane``: the fitted circle's plane as a thin translucent disc (twice the circle's radius),
- ``fitted_circle``: the fitted 3-D circle,
- ``circle_normal``: the plane's normal at the circle centre (10 cm, blue), turned to the
  side the tool presses from,
- ``constraint_normal``: in a constraints artifact, the estimated constraint's normal
  (magenta), turned the same way: the demonstration's ``normal`` attribute (3,) when it has
  one, else the surface model's ``surface_normal`` n̂ when it was fitted (not NaN); with the
  surface model's offset d̂ (``surface_offset``), also ``constraint_plane``, the plane
  n̂·x = d̂ as a translucent magenta disc at the point nearest the circle centre.

The artifact is read through its schema (:func:`lwcpl_cli.artifacts.hdf5.open_artifact`) but
only for what is drawn, so it does not depend on the rest of the layout.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.artifacts.dataset import read_circle
from lwcpl_cli.artifacts.hdf5 import artifact_kind, check_output, get_attr, open_artifact
from lwcpl_cli.errors import ArtifactError, UsageError
from lwcpl_cli.kinematics import tool_states
from lwcpl_cli.logs.writers import write_ros2_mcap
from lwcpl_cli.robots import ROBOT_KEYS, robot_from_description
from lwcpl_cli.sim.scene import ESTIMATE_RGBA, NORMAL_RGBA, Motion, arrow, circle_marker, circle_points, plane_marker, scene_streams

if TYPE_CHECKING:
    from lwcpl_cli.artifacts.dataset import Circle

Array = NDArray[np.float64]
KINDS = {"lwcpl.dataset": "dataset", "lwcpl.constraints": "constraints"}
NORMAL_LENGTH = 0.1  # m


@dataclass
class DemoView:
    """What is drawn of one demonstration."""

    name: str
    kind: str  # dataset or constraints
    t: Array
    q: Array
    u: Array
    wrench: Array | None
    circle: Circle | None
    normal: Array | None  # the estimated constraint's normal, when the artifact has one
    robot: dict[str, Any]
    names: list[str]
    offset: float | None = None  # d̂ of the estimated plane n̂·x = d̂, m
    normal_source: str = ""  # the attribute the normal was read from
    model: str = ""  # the constraint model the artifact kept for this demonstration


def read_demo(path: str | os.PathLike[str], demo: str | None = None) -> DemoView:
    """Read demonstration ``demo`` (default: the first) of a dataset or constraints artifact."""
    kind = artifact_kind(path)
    if kind not in KINDS:
        what = "not an lwcpl artifact" if kind is None else f"a {kind} artifact"
        raise ArtifactError(f"{path} is {what}; lwcpl view reads a dataset or constraints artifact", path=str(path))
    with open_artifact(path, KINDS[kind]) as f:
        names = list(f["demos"])
        if not names:
            raise ArtifactError(f"{path} holds no demonstrations", path=str(path))
        name = names[0] if demo is None else demo
        if name not in f["demos"]:
            raise UsageError(f"no demonstration {name!r} in {path}; it has {', '.join(names)}", path=str(path))
        g = f["demos"][name]
        robot = {k: get_attr(f, k) for k in ROBOT_KEYS if k in f.attrs}
        source, normal, offset = _estimated_normal(g, path, name) if KINDS[kind] == "constraints" else ("", None, None)
        view = DemoView(
            name=name, kind=KINDS[kind], t=np.asarray(g["t"][()], float), q=np.asarray(g["q"][()], float),
            u=np.asarray(g["u"][()], float), wrench=np.asarray(g["wrench"][()], float) if "wrench" in g else None,
            circle=read_circle(g), normal=normal, robot=robot, names=names, offset=offset, normal_source=source,
            model=str(get_attr(g, "model", "")),
        )
    _check(view, path)
    return view


def _estimated_normal(g: Any, path: Any, name: str) -> tuple[str, Array | None, float | None]:
    """(attribute, unit normal, plane offset) of a constraints demo: ``normal``, else a fitted ``surface_normal``."""
    for key in ("normal", "surface_normal"):
        value = get_attr(g, key)
        if value is None:
            continue
        n = np.asarray(value, dtype=float).reshape(-1)
        if key == "surface_normal" and n.shape == (3,) and not np.any(np.isfinite(n)):
            continue  # NaN: the surface model was not fitted
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ArtifactError(f"{path}: demos/{name} has a {key!r} that is not a non-zero 3-vector: {n.tolist()}",
                                path=str(path))
        d = get_attr(g, "surface_offset") if key == "surface_normal" else None
        offset = float(d) / float(np.linalg.norm(n)) if d is not None and np.isfinite(float(d)) else None
        return key, n / np.linalg.norm(n), offset
    return "", None, None


def _check(v: DemoView, path: Any) -> None:
    k = v.t.shape[0]
    where = f"{path}: demos/{v.name}"
    if k < 2 or v.q.shape[0] != k or v.u.shape != v.q.shape or (v.wrench is not None and v.wrench.shape != (k, 6)):
        raise ArtifactError(f"{where} has {k} times, q {v.q.shape}, u {v.u.shape}: nothing to show", path=str(path))
    arrays = [v.t, v.q, v.u] + ([v.wrench] if v.wrench is not None else [])
    if not all(np.all(np.isfinite(a)) for a in arrays) or np.any(np.diff(v.t) <= 0):
        raise ArtifactError(f"{where} has non-finite values or times that do not increase; re-create the artifact",
                            path=str(path))


def demo_markers(v: DemoView, position: Array, tool_z: Array, t_ns: int = 0) -> list[Any]:
    """/surface markers of a demonstration at ``t_ns``; normals turned against the mean tool z axis.

    position, tool_z : (K, 3) the tool point and z axis at every sample (world).
    """
    out: list[Any] = []
    c = v.circle
    press = np.mean(tool_z, axis=0)

    def outward(n: Array) -> Array:
        n = np.asarray(n, float) / np.linalg.norm(n)
        return -n if n @ press > 0 else n

    if c is not None and np.isfinite(c.radius) and c.radius > 0:
        n = outward(c.normal)
        out += [plane_marker(t_ns, c.centre, n, 2 * c.radius),
                circle_marker(t_ns, "fitted_circle", circle_points(c.centre, c.radius, n)),
                arrow(t_ns, "circle_normal", c.centre, c.centre + NORMAL_LENGTH * n, NORMAL_RGBA)]
    if v.normal is not None:
        origin = c.centre if c is not None else np.mean(position, axis=0)
        n = outward(v.normal)
        if v.offset is not None:  # on the estimated plane n̂·x = d̂ (n̂ as stored, before turning)
            origin = origin - (origin @ v.normal - v.offset) * v.normal
            size = 2 * c.radius if c is not None else 0.05
            out.append(plane_marker(t_ns, origin, n, 2 * size, ns="constraint_plane", rgba=(*ESTIMATE_RGBA[:3], 0.3)))
        out.append(arrow(t_ns, "constraint_normal", origin, origin + NORMAL_LENGTH * n, ESTIMATE_RGBA))
    return out


def write_demo_mcap(
    path: str | os.PathLike[str], out: str | os.PathLike[str], *, demo: str | None = None, force: bool = False
) -> tuple[Path, DemoView]:
    """Write demonstration ``demo`` of artifact ``path`` as a Foxglove scene MCAP at ``out``."""
    from scipy.spatial.transform import Rotation


    target = check_output(out, force, inputs=[path])
    v = read_demo(path, demo)
    robot = robot_from_description(v.robot, where=str(path))
    if v.q.shape[1] != robot.nq:
        raise ArtifactError(f"{path}: demos/{v.name} has {v.q.shape[1]} joints, the {robot.name} model {robot.nq}",
                            path=str(path))
    states = tool_states(robot, v.q)
    t = v.t - v.t[0] if v.t[0] < 0 else v.t  # MCAP log times are unsigned
    motion = Motion(t=t, q=v.q, u=v.u, position=states.position,
                    quaternion=np.asarray(Rotation.from_matrix(states.rotation).as_quat()), rotation=states.rotation,
                    wrench=v.wrench)
    markers = demo_markers(v, states.position, states.z_axis, int(round(t[0] * 1e9)))
    meta = {"lwcpl.view": {"source": str(path), "kind": v.kind, "demo": v.name}}
    return write_ros2_mcap(target, scene_streams(robot, motion, markers=markers), force=force, metadata=meta), v
