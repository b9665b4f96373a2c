"""Batched tool kinematics over K joint configurations (pinocchio, LOCAL_WORLD_ALIGNED).

Notation (paper eqs. 25-31): t_T tool origin, x_T, y_T, z_T tool axes (columns of R),
J̄_T the 6×q geometric Jacobian [v; ω] at the tool point in world axes,
∂t_T/∂q = J_v and ∂a/∂q = ω × a for each tool axis a.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError
from lwcpl_cli.robots import Robot

if TYPE_CHECKING:
    import pinocchio


@dataclass(frozen=True)
class ToolStates:
    """Tool poses and Jacobians, all arrays batched over the first axis.

    Attributes
    ----------
    position : shape (K, 3), metres, world frame
    rotation : shape (K, 3, 3), columns x_T, y_T, z_T
    jacobian : shape (K, 6, n), [linear; angular] at the tool point, world axes
    """

    position: NDArray[np.float64]
    rotation: NDArray[np.float64]
    jacobian: NDArray[np.float64]

    @property
    def x_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 0]

    @property
    def y_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 1]

    @property
    def z_axis(self) -> NDArray[np.float64]:
        return self.rotation[:, :, 2]

    def take(self, rows: NDArray[np.intp] | NDArray[np.bool_]) -> ToolStates:
        """The states of the samples ``rows`` (indices or a (K,) mask)."""
        return ToolStates(self.position[rows], self.rotation[rows], self.jacobian[rows])

    @staticmethod
    def concat(parts: Sequence[ToolStates]) -> ToolStates:
        """The states of several sample sets, one after another."""
        return ToolStates(*(np.concatenate([getattr(p, k) for p in parts]) for k in ("position", "rotation", "jacobian")))


_THREAD = threading.local()
_VIEW_MIN_SAMPLES = 32


def _scratch(robot: Robot) -> pinocchio.Data:
    """This thread's pinocchio Data for ``robot``, made once: ``createData`` takes ≈80 µs, as
    long as 60 samples of kinematics (the report's closed loop calls this 600 times a path).
    Every call below overwrites what it reads, so reuse gives the same bits."""
    cache = getattr(_THREAD, "data", None)
    if cache is None:
        cache = _THREAD.data = weakref.WeakKeyDictionary()
    data = cache.get(robot)
    if data is None:
        data = cache[robot] = robot.new_data()
    return data


def tool_states(robot: Robot, q: NDArray[np.float64], jacobian: NDArray[np.float64] | None = None) -> ToolStates:
    """Forward kinematics and the tool Jacobian for every row of ``q`` (shape (K, n)); the
    Jacobians are written into ``jacobian`` (K, 6, n) when given."""
    import pinocchio as pin

    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    k, n = q.shape
    if n != robot.nq:
        raise UsageError(f"expected q with {robot.nq} columns, got {n}")
    model, data, fid = robot.model, _scratch(robot), robot.tool_frame_id
    jac = np.empty((k, 6, n)) if jacobian is None else jacobian
    frame, frame_jacobian = pin.LOCAL_WORLD_ALIGNED, pin.computeFrameJacobian
    # a reference into data.oMf, updated in place by every call: indexing oMf per sample
    # cost 1.4 µs, more than the Jacobian itself (measured, pinocchio 4.1)
    tool = data.oMf[fid]
    # the view's checks cost ≈10 µs: not worth it for the controller's few samples a call
    raw = _pose_view(tool) if k >= _VIEW_MIN_SAMPLES else None
    if raw is None:
        return _tool_states_copying(model, data, fid, tool, q, jac)
    pose = np.empty((k, 12))
    # zip over row views: ``jac[i] = ...`` parses an index per sample (measured 0.03 µs slower)
    for qi, ji, pi in zip(q, jac, pose, strict=True):  # pinocchio has no batched API; each call is ~1 µs of C++
        ji[...] = frame_jacobian(model, data, qi, fid, frame)
        pi[...] = raw  # a copy of 12 doubles, no 4×4 ``homogeneous`` array built (0.24 µs a sample)
    rotation = np.ascontiguousarray(pose[:, :9].reshape(k, 3, 3).transpose(0, 2, 1))  # stored column-major
    return ToolStates(np.ascontiguousarray(pose[:, 9:]), rotation, jac)


def _pose_view(tool: pinocchio.SE3) -> NDArray[np.float64] | None:
    """The 12 doubles of the SE3 ``tool`` (its rotation column-major, then its translation) as
    one live view into pinocchio's memory, or None where pinocchio does not lay them out so.

    eigenpy hands out ``rotation`` and ``translation`` as views of the C++ object, and Eigen
    stores SE3's 3×3 rotation column-major with the translation right after it; the checks
    below make sure of both before anything is read through the wider view.
    """
    from numpy.lib.stride_tricks import as_strided

    rot, trans = tool.rotation, tool.translation
    start = rot.__array_interface__["data"][0]
    if (rot.flags.owndata or trans.flags.owndata or rot.strides != (8, 24) or trans.strides != (8,)
            or trans.__array_interface__["data"][0] != start + 9 * 8):
        return None
    view = as_strided(rot, shape=(12,), strides=(8,), writeable=False)
    if not (np.array_equal(view[:9], rot.ravel(order="F")) and np.array_equal(view[9:], trans)):
        return None
    return view


def _tool_states_copying(model: pinocchio.Model, data: pinocchio.Data, fid: int, tool: pinocchio.SE3,
                         q: NDArray[np.float64], jac: NDArray[np.float64]) -> ToolStates:
    """:func:`tool_states` through ``homogeneous`` (a new 4×4 array a sample): the same bits."""
    import pinocchio as pin

    pose = np.empty((q.shape[0], 4, 4))
    for i, qi in enumerate(q):
        jac[i] = pin.computeFrameJacobian(model, data, qi, fid, pin.LOCAL_WORLD_ALIGNED)
        pose[i] = tool.homogeneous
    return ToolStates(np.ascontiguousarray(pose[:, :3, 3]), np.ascontiguousarray(pose[:, :3, :3]), jac)


def tool_positions(robot: Robot, q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The tool point t_T for every row of ``q`` (K, n), shape (K, 3): forward kinematics only.

    ``pin.framesForwardKinematics`` without the Jacobian: the same positions, bit for bit, as
    :func:`tool_states` at a fraction of its time and none of its (K, 6, n) memory.
    """
    import pinocchio as pin

    q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
    if q.shape[1] != robot.nq:
        raise UsageError(f"expected q with {robot.nq} columns, got {q.shape[1]}")
    model, data, fid = robot.model, _scratch(robot), robot.tool_frame_id
    forward = pin.framesForwardKinematics
    tool = data.oMf[fid]  # updated in place by every call
    out = np.empty((q.shape[0], 3))
    for i, qi in enumerate(q):
        forward(model, data, qi)
        out[i] = tool.translation
    return out


def tool_point_jacobian(states: ToolStates, out: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Φ_A of eq. 27: [∂t_T/∂q; ∂x_T/∂q; ∂y_T/∂q], shape (K, 9, n), written into ``out`` when given."""
    jac = states.jacobian
    out = np.empty((jac.shape[0], 9, jac.shape[2])) if out is None else out
    out[:, :3] = jac[:, :3]
    _cross_columns(jac[:, 3:], states.rotation[:, :, 0], out[:, 3:6])
    _cross_columns(jac[:, 3:], states.rotation[:, :, 1], out[:, 6:9])
    return out


def _cross_columns(omega: NDArray[np.float64], a: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """out[:, :, j] = ω_j × a for ω (K, 3, n) and a (K, 3), written into ``out`` (K, 3, n).

    The same products and differences as ``np.cross(omega, a[:, :, None], axis=1)`` (so the
    same bits), without its axis moves and temporaries: 3× faster at K = 2000 (measured).
    Where each component of ω and ``out`` is one run of K·n doubles (component-major memory),
    a's components are spread over the n columns first: broadcast, they made numpy loop n
    values at a time (2× slower, measured).
    """
    k, _, n = omega.shape
    if omega[:, 0].flags.c_contiguous and out[:, 0].flags.c_contiguous:
        a0, a1, a2 = (np.repeat(a[:, i], n).reshape(k, n) for i in range(3))
    else:
        a0, a1, a2 = (a[:, i, None] for i in range(3))
    np.subtract(omega[:, 1] * a2, omega[:, 2] * a1, out=out[:, 0])
    np.subtract(omega[:, 2] * a0, omega[:, 0] * a2, out=out[:, 1])
    np.subtract(omega[:, 0] * a1, omega[:, 1] * a0, out=out[:, 2])
