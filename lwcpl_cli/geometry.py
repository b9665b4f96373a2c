"""Small 3-D geometry shared by the generator, the simulator and the plots (numpy only).

Angles are radians here; the CLI converts the degrees it is given (``--roll``, ``--pitch``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
_EYE3 = np.eye(3)
_EZ = _EYE3[2]


def normal_from_roll_pitch(roll: float, pitch: float) -> Array:
    """World z turned by ``roll`` about world x, then ``pitch`` about world y (radians), shape (3,).

    The same rotation as ``Rotation.from_euler("xy", [roll, pitch]).apply([0, 0, 1])``,
    written as the matrix product because scipy's quaternion path differs in the last bit,
    and sample_logs/ must regenerate bit for bit (tests/test_synth_sample_logs.py).
    """
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    return ry @ rx @ _EZ


def perpendicular_axes(v: Array, helper: int = 0) -> tuple[Array, Array]:
    """Unit e1, e2 spanning the plane ⊥ unit ``v``, with (e1, e2, v) right-handed.

    e1 is world axis ``helper`` (0 x, 1 y) projected onto the plane, so for a surface normal
    the axes are world x and y tilted with it; the other of x and y is taken when ``v`` lies
    within 26° of that axis (|v_helper| ≥ 0.9), where the projection would be ill-conditioned.
    """
    h = helper if abs(v[helper]) < 0.9 else 1 - helper
    e1 = _EYE3[h] - v[h] * v
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(v, e1)
