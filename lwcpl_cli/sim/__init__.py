"""Closed-loop replay of a learned policy on a simulated KUKA iiwa (paper Section VI).

Notation (paper eqs. 38-39, SIM_NOTES.md):

- q (n,), u = q̇ (n,): joint positions (rad) and commanded joint speeds (rad/s).
- t_T, R = [x_T y_T z_T]: tool point and tool axes in world coordinates (pinocchio ``oMf``).
- w = [f; m] (6,): the wrench the tool exerts on the surface, about the tool point, in tool
  axes (N, Nm); pressing into the surface gives f_z > 0.
- e_F = [f_c − f_z, −m_x, −m_y] (eq. 38), the force/torque alignment error.
- J̄_T (6, n): geometric Jacobian [v; ω] at the tool point, world axes; J6 = diag(Rᵀ, Rᵀ) J̄_T
  the same in tool axes; S (3, 6) selects [v_z, ω_x, ω_y], so J_F = S J6 (eq. 39).
- u = J_F⁺ b + (I − J_F⁺ J_F) π̃(q) with b = Kp e_F (+ Kd ė_F).

Modules: :mod:`.surfaces` (flat, cylinder, sphere), :mod:`.world` (PyBullet),
:mod:`.controller` (eqs. 38-39), :mod:`.policy_adapter` (learned and stand-in null-space policies),
:mod:`.tool` (per-step kinematics, start pose), :mod:`.run` (the loop), :mod:`.metrics`,
:mod:`.recording` (the MCAP, a Foxglove scene built by :mod:`.scene`), :mod:`.video` (``--video``),
:mod:`.plot`, :mod:`.replay` (what `lwcpl simulate` calls; its ``replay`` function is not
re-exported here, where the name is the module's).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

_EXPORTS = {
    "simulate": ".run", "SimulationConfig": ".run", "SimulationResult": ".run",
    "ReplayOptions": ".replay", "write_outputs": ".replay",
    "Surface": ".surfaces", "make_surface": ".surfaces",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from lwcpl_cli.sim.replay import ReplayOptions, write_outputs
    from lwcpl_cli.sim.run import SimulationConfig, SimulationResult, simulate
    from lwcpl_cli.sim.surfaces import Surface, make_surface
