"""Surfaces to wipe: flat (any normal), cylinder and sphere, as PyBullet primitive shapes.

Each surface is placed by its *apex* p (the point the tool is sent to, world m) and the
outward unit normal n there. Curved surfaces bulge towards the tool: a cylinder's axis and
a sphere's centre lie at p − R n. PyBullet's own box/cylinder/sphere shapes are used
because meshes and heightfields are zero-thickness shells that give noisy contact forces
(SIM_NOTES.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.errors import UsageError

SURFACE_KINDS = ("flat", "cylinder", "sphere")
_PLATE_HALF = (0.3, 0.3, 0.05)  # half extents of the flat plate, m
_CYLINDER_LENGTH = 1.2  # m
_EZ = np.array([0.0, 0.0, 1.0])


def unit(v: NDArray[np.float64] | Sequence[float], what: str = "vector") -> NDArray[np.float64]:
    """``v`` scaled to unit length; a UsageError for a zero or non-3-vector."""
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise UsageError(f"expected a 3-vector for the {what}, got {list(a)}")
    norm = float(np.linalg.norm(a))
    if norm < 1e-9:
        raise UsageError(f"the {what} must not be zero")
    return a / norm


def quaternion_from_z(z: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The shortest-arc quaternion (x, y, z, w) that turns the world z axis onto unit vector ``z``."""
    import pinocchio as pin  # lazy: a surface is made and described without loading pinocchio

    x, y, zc, w = (float(c) for c in pin.Quaternion.FromTwoVectors(_EZ, np.asarray(z, float)).coeffs())
    return (x, y, zc, w)


@dataclass(frozen=True)
class Primitive:
    """A solid placed in the world: ``shape`` box / cylinder / sphere, centre (3,) m,
    orientation (x, y, z, w) turning world z onto the solid's z (a cylinder's axis), full
    extents (3,) m along its own axes (a cylinder's: 2R, 2R, length)."""

    shape: str
    position: NDArray[np.float64]
    orientation: tuple[float, float, float, float]
    size: tuple[float, float, float]


@dataclass(frozen=True)
class Surface:
    """A surface: ``kind``, apex (3,), outward normal at the apex (3,), radius, axis (3,).

    ``radius`` and ``axis`` are 0 / zeros for flat surfaces; ``axis`` is the cylinder axis.
    """

    kind: str
    apex: NDArray[np.float64]
    normal: NDArray[np.float64]
    radius: float = 0.0
    axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    @property
    def centre(self) -> NDArray[np.float64]:
        """Cylinder axis point or sphere centre (world m); the apex for a flat surface."""
        return self.apex - self.radius * self.normal

    def normals_at(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Outward unit normals at the surface points nearest ``points`` (shape (K, 3))."""
        pts = np.atleast_2d(points)
        if self.kind == "flat":
            return np.broadcast_to(self.normal, pts.shape).copy()
        d = pts - self.centre
        if self.kind == "cylinder":
            d = d - np.outer(d @ self.axis, self.axis)
        return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)

    def distance(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance of ``points`` (K, 3) from the surface, positive outside (m)."""
        pts = np.atleast_2d(points)
        if self.kind == "flat":
            return (pts - self.apex) @ self.normal
        d = pts - self.centre
        if self.kind == "cylinder":
            d = d - np.outer(d @ self.axis, self.axis)
        return np.linalg.norm(d, axis=1) - self.radius

    def describe(self) -> dict[str, Any]:
        """What the simulation artifact records about the surface."""
        return {
            "kind": self.kind,
            "apex": [float(v) for v in self.apex],
            "normal": [float(v) for v in self.normal],
            "radius": float(self.radius),
            "axis": [float(v) for v in self.axis],
        }

    def primitive(self) -> Primitive:
        """The solid that stands for the surface in PyBullet (and in the Foxglove scene)."""
        if self.kind == "flat":
            size = (2.0 * _PLATE_HALF[0], 2.0 * _PLATE_HALF[1], 2.0 * _PLATE_HALF[2])
            return Primitive("box", self.apex - _PLATE_HALF[2] * self.normal, quaternion_from_z(self.normal), size)
        d = 2.0 * self.radius
        if self.kind == "cylinder":
            return Primitive("cylinder", self.centre, quaternion_from_z(self.axis), (d, d, _CYLINDER_LENGTH))
        return Primitive("sphere", self.centre, (0.0, 0.0, 0.0, 1.0), (d, d, d))

    def create(self, pb: Any, client: int) -> int:
        """Add the surface to PyBullet as a fixed body; returns its body id."""
        prim = self.primitive()
        if prim.shape == "box":
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[s / 2 for s in prim.size], physicsClientId=client)
        elif prim.shape == "cylinder":
            shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=self.radius, height=prim.size[2], physicsClientId=client)
        else:
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.radius, physicsClientId=client)
        return int(pb.createMultiBody(0.0, shape, -1, list(prim.position), prim.orientation, physicsClientId=client))


def make_surface(
    kind: str,
    apex: NDArray[np.float64] | Sequence[float],
    normal: NDArray[np.float64] | Sequence[float] = (0.0, 0.0, 1.0),
    *,
    radius: float = 0.4,
    axis: NDArray[np.float64] | Sequence[float] | None = None,
) -> Surface:
    """Build and check a surface; ``axis`` defaults to the world x axis made normal to n."""
    if kind not in SURFACE_KINDS:
        raise UsageError(f"unknown surface {kind!r}; expected one of {', '.join(SURFACE_KINDS)}")
    n = unit(normal, "surface normal")
    p = np.asarray(apex, dtype=float).reshape(3)
    if kind == "flat":
        return Surface("flat", p, n)
    if not np.isfinite(radius) or radius <= 0.05:
        raise UsageError(f"expected a surface radius above 0.05 m, got {radius}")
    if kind == "sphere":
        return Surface("sphere", p, n, float(radius))
    return Surface("cylinder", p, n, float(radius), _cylinder_axis(n, axis))


def _cylinder_axis(n: NDArray[np.float64], axis: NDArray[np.float64] | Sequence[float] | None) -> NDArray[np.float64]:
    a = np.array([1.0, 0.0, 0.0]) if axis is None else unit(axis, "cylinder axis")
    a = a - (a @ n) * n
    if np.linalg.norm(a) < 1e-6:
        if axis is not None:
            raise UsageError("the cylinder axis must not be parallel to the surface normal")
        a = np.array([0.0, 1.0, 0.0]) - n[1] * n
    return a / np.linalg.norm(a)
