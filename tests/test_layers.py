"""Layering and error-plumbing rules of issue 13: what a module may import, how the library
names its parameters, and how errors get context without being changed in flight."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lwcpl_cli.cli.common import cli_message, error_text
from lwcpl_cli.errors import DataLossError, EstimationError, LwcplError, TopicError, UsageError

NUMERICS = [
    "lwcpl_cli.demos", "lwcpl_cli.ingest.circle", "lwcpl_cli.ingest.crop", "lwcpl_cli.ingest.points",
    "lwcpl_cli.ingest.report", "lwcpl_cli.constraints", "lwcpl_cli.constraint_models", "lwcpl_cli.locally_weighted",
    "lwcpl_cli.metrics", "lwcpl_cli.sim.metrics", "lwcpl_cli.sim.run", "lwcpl_cli.synth.truth", "lwcpl_cli.synth.protocol",
]


def test_numerics_do_not_import_h5py() -> None:
    # the domain types live in lwcpl_cli.demos; only artifacts/ (reading, writing) needs h5py
    code = f"import sys; import {', '.join(NUMERICS)}; print('h5py' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_the_artifact_reader_does_not_derive_the_truth() -> None:
    # read_truth is I/O only: it loads no robot and runs no kinematics
    code = ("import sys; from lwcpl_cli.artifacts import truth; "
            "print(any(m in sys.modules for m in ('lwcpl_cli.synth.truth', 'lwcpl_cli.kinematics', 'pinocchio')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def test_cli_message_maps_whole_parameter_names_only() -> None:
    assert cli_message("rank must be between 1 and 6 (s < n), got 9", ("rank",)) == "--rank must be between 1 and 6 (s < n), got 9"
    # "rank(H)" and "ranked" are not the parameter; "min_weight" becomes its flag
    assert cli_message("rank(H) ranked; min_weight bad", ("rank", "min_weight")) == "--rank(H) ranked; --min-weight bad"
    assert cli_message("no parameter here", ()) == "no parameter here"
    assert cli_message("rate_hz must be between 10 and 1000 Hz", ("rate_hz",)) == "--rate must be between 10 and 1000 Hz"
    assert error_text(UsageError("exclude x: no such demonstration", params=("exclude",))) == "--exclude x: no such demonstration"


def test_reworded_gives_context_without_changing_the_original() -> None:
    orig = TopicError("joint_topic /x: no such topic", topic="/x", path="a.mcap", params=("joint_topic",))
    new = orig.reworded("a.mcap: joint_topic /x: no such topic")
    assert type(new) is TopicError and new is not orig
    assert (new.topic, new.path, new.params, new.exit_code) == ("/x", "a.mcap", ("joint_topic",), orig.exit_code)
    assert str(new) == new.message == "a.mcap: joint_topic /x: no such topic"
    assert str(orig) == "joint_topic /x: no such topic"
    est = EstimationError("too few samples").reworded("demo 'a': too few samples")
    assert isinstance(est, EstimationError) and est.exit_code == 6


def test_data_loss_is_an_lwcpl_error_with_exit_3() -> None:
    exc = DataLossError(["log truncated after byte 10: read 5 messages"])
    assert isinstance(exc, LwcplError) and exc.exit_code == 3
    assert exc.lines == ["log truncated after byte 10: read 5 messages"] and str(exc) == exc.lines[0]
    assert str(DataLossError([])) == "completed with data loss"


@pytest.mark.parametrize(("kw", "msg"), [
    ({"parts": ("table1", "nope")}, "unknown parts nope; expected some of table1, noise, closed-form"),
    ({"parts": ()}, "unknown parts ''"),
    ({"trials": 0}, "trials and jobs must be at least 1, got 0 and 1"),
    ({"jobs": 0}, "trials and jobs must be at least 1, got 1 and 0"),
    ({"sizes": (150, 0)}, "sizes must be positive sample counts, got 150, 0"),
])
def test_run_benchmark_checks_its_parameters(kw: dict, msg: str) -> None:  # type: ignore[type-arg]
    from lwcpl_cli.bench.runner import run_benchmark

    args = {"trials": 1, "jobs": 1, "parts": ("closed-form",), "sizes": (150,)} | kw
    trials = args.pop("trials")
    with pytest.raises(UsageError, match=msg.replace("(", r"\(")) as exc:
        run_benchmark(trials, **args)  # refused before any work
    assert exc.value.params


@pytest.mark.parametrize(("args", "msg"), [
    (("nope", 3, 100.0), "unknown mode 'nope'; expected one of human, protocol"),
    (("human", 0, 100.0), "orientations must be at least 1, got 0"),
    (("human", 3, 5.0), "rate_hz must be between 10 and 1000 Hz, got 5.0"),
    (("human", 3, float("nan")), "rate_hz must be between 10 and 1000 Hz, got nan"),
])
def test_synth_checks_its_parameters(args: tuple, msg: str) -> None:  # type: ignore[type-arg]
    from lwcpl_cli.synth.generate import check_synth

    with pytest.raises(UsageError, match=msg):
        check_synth(*args)
    check_synth("protocol", 3)  # a protocol run has no log rate


def test_synth_protocol_refuses_a_layout_before_writing(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from lwcpl_cli.robots import load_robot
    from lwcpl_cli.synth.generate import synth_protocol
    from lwcpl_cli.synth.protocol import ProtocolConfig

    out = tmp_path / "out"
    with pytest.raises(UsageError, match="raise --configs"):
        synth_protocol(out, load_robot("iiwa"), ProtocolConfig(orientations=5, configs=2), seed=0)
    assert not out.exists()


def test_simulated_circle_is_the_ingest_circle_type() -> None:
    # one Circle type for a fitted circle, whether ingest or the simulator fitted it
    from lwcpl_cli.demos import Circle
    from lwcpl_cli.sim.metrics import fit_circle

    th = np.linspace(0, 4 * np.pi, 400)
    path = np.column_stack([0.5 + 0.05 * np.cos(th), 0.05 * np.sin(th), np.full_like(th, 0.3)])
    c = fit_circle(path)
    assert isinstance(c, Circle) and c.radius == pytest.approx(0.05) and c.laps == pytest.approx(2.0, abs=0.01)
    bad = fit_circle(np.zeros((5, 3)))
    assert isinstance(bad, Circle) and np.isnan(bad.radius) and np.isnan(bad.centre).all()


def test_a_finding_is_a_string_with_a_code() -> None:
    import json
    import pickle

    from lwcpl_cli.findings import Finding, codes, has

    f = Finding("weak-row", "a constraint row hardly involves the actions")
    assert f == "a constraint row hardly involves the actions" and f.code == "weak-row"
    assert f"{f}" == f.message and json.dumps([f]) == '["a constraint row hardly involves the actions"]'
    back = pickle.loads(pickle.dumps(f))  # the benchmark's worker processes send them back
    assert isinstance(back, Finding) and back.code == "weak-row" and back == f
    assert codes([f, "plain, read back from an artifact"]) == ["weak-row", ""]
    assert has([f], "weak-row", "ambiguous") and not has(["weak-row"], "weak-row")  # codes, never wording
