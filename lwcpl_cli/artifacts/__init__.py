"""HDF5 artifacts: one module per artifact kind, the common machinery in :mod:`.hdf5`.

Each kind has a ``read_*``/``write_*`` pair; writers are atomic and refuse to overwrite
unless ``force``; readers check the schema (:class:`~lwcpl_cli.errors.ArtifactError`, exit 4).
The domain types they read and write (Circle, Demo, Dataset, Truth) live in :mod:`lwcpl_cli.demos`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

_EXPORTS = {
    "read_dataset": ".dataset", "write_dataset": ".dataset",
    "ConstraintSet": ".constraints", "DemoConstraint": ".constraints", "read_constraints": ".constraints", "write_constraints": ".constraints",
    "read_policy": ".policy", "write_policy": ".policy",
    "SimulationRecord": ".simulation", "read_simulation": ".simulation", "write_simulation": ".simulation",
    "read_truth": ".truth", "write_truth": ".truth",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from lwcpl_cli.artifacts.constraints import ConstraintSet, DemoConstraint, read_constraints, write_constraints
    from lwcpl_cli.artifacts.dataset import read_dataset, write_dataset
    from lwcpl_cli.artifacts.policy import read_policy, write_policy
    from lwcpl_cli.artifacts.simulation import SimulationRecord, read_simulation, write_simulation
    from lwcpl_cli.artifacts.truth import read_truth, write_truth
