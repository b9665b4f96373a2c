"""The public surface: every exported name resolves to the object its module defines, and
importing the package loads none of the heavy dependencies."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

PACKAGES = ["lwcpl_cli", "lwcpl_cli.logs", "lwcpl_cli.ingest", "lwcpl_cli.artifacts", "lwcpl_cli.sim",
            "lwcpl_cli.workflow", "lwcpl_cli.synth"]


@pytest.mark.parametrize("name", PACKAGES)
def test_every_exported_name_is_its_modules_object(name):
    pkg = importlib.import_module(name)
    exports = getattr(pkg, "_EXPORTS", {})
    assert pkg.__all__ and len(set(pkg.__all__)) == len(pkg.__all__)
    for attr in pkg.__all__:
        value = getattr(pkg, attr)
        if attr in exports:  # lazily exported: the very object of the module named in the table
            assert value is getattr(importlib.import_module(exports[attr], name), attr), attr
        assert attr in dir(pkg)
    with pytest.raises(AttributeError, match=f"module '{name}' has no attribute 'no_such_name'"):
        _ = pkg.no_such_name


def test_the_entry_points_are_exported():
    import lwcpl_cli

    for attr in ("estimate_constraint", "estimate", "LocallyWeightedPolicy", "estimate_dataset", "fit_policy",
                 "evaluate_policy", "ingest_logs", "open_log", "simulate", "replay", "nupe", "ncpe", "ncce",
                 "load_robot", "read_policy", "run_pipeline"):
        assert attr in lwcpl_cli.__all__, attr


def test_submodules_stay_importable_by_name():
    from lwcpl_cli.artifacts import hdf5
    from lwcpl_cli.sim import replay as replay_module

    assert hdf5.__name__ == "lwcpl_cli.artifacts.hdf5"
    assert replay_module.__name__ == "lwcpl_cli.sim.replay"  # sim does not re-export the function


def test_import_loads_no_heavy_dependency():
    code = ("import sys, lwcpl_cli, lwcpl_cli.logs, lwcpl_cli.ingest, lwcpl_cli.artifacts, lwcpl_cli.sim, "
            "lwcpl_cli.workflow; print(sorted(m for m in ('pinocchio', 'h5py', 'scipy', 'pybullet', 'matplotlib', "
            "'mcap', 'rosbags') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
