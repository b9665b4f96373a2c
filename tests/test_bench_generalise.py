"""Issue 12's protocol replay measure (benchmarks/bench_generalise.py) against the generator's own policy."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from lwcpl_cli.constraints import estimate_constraint
from lwcpl_cli.synth.protocol import ProtocolConfig

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_generalise.py"


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_generalise", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_true_policy_reproduces_its_held_out_demonstrations(bench: ModuleType, robot) -> None:
    """The measure replays each trajectory as the protocol made it, so the generator's π scores zero
    error on every one; the old measure (12 s from the first start, against the commanded radius)
    fails that same π by tens of per cent on this trial: it scored the protocol, not the learning."""
    d = bench.protocol_trial(robot, 1)
    name = d["test_names"][0]
    demo = d["ds"].demo(name)
    W = estimate_constraint(robot, demo.q, demo.u, check=False, name=name).W
    truth = bench.TruePolicy(robot, ProtocolConfig().params, bench._fields({}, d["train"].q, d["seed"]))
    res = bench.protocol_replays(robot, truth, demo, W, ProtocolConfig().points)
    assert len(res) == demo.q.shape[0] // ProtocolConfig().points == 3
    assert max(abs(e) for e, _ in res) < 1e-9
    old = bench.replay_figures(robot, truth, W, demo.q[0], demo.circle.centre, demo.circle.normal, demo.circle.radius,
                               bench.STEPS, 0.02)[0]
    assert abs(old) > 0.3
    # a learned policy is measured alike and does not reproduce them exactly
    pol = bench._policy(robot, "lwcpl", "wiping", {}, bench._fields({}, d["train"].q, d["seed"]), d["seed"],
                        d["train"], d["states"])
    errs = [e for e, _ in bench.protocol_replays(robot, pol, demo, W, ProtocolConfig().points)]
    assert np.all(np.isfinite(errs)) and max(abs(e) for e in errs) > 1e-3
