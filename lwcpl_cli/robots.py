"""Robot models by name or URDF, with the tool frame added (pinocchio ``model``, immutable).

The tool frame is the tip frame moved by ``tool_offset`` (metres, in tip axes); it is part
of the model and recorded in every artifact so that a policy is only replayed on the robot
it was learned on. Named robots: the KUKA iiwa of pybullet_data and the 6- and 7-DOF arms
of example-robot-data (:func:`known_robots`), each reduced to its arm joints. A URDF given
with ``urdf`` is reduced to the joints on the chain from its root to the tip frame; every
other joint (fingers, jaws, a torso, a head, wheels) is locked at its neutral value and
listed in ``Robot.locked_joints``. Default tool offset: 0.10 m along the tip's z axis for
named robots (the sponge holder on the flange), 0 for a URDF (the tip frame the user names
is the tool point).
"""

from __future__ import annotations

import os
import sysconfig
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from lwcpl_cli.c_stderr import captured_c_stderr
from lwcpl_cli.errors import ArtifactError, UsageError
from lwcpl_cli.logs.model import TOOL_FRAME
from lwcpl_cli.outputs import sha256_file

if TYPE_CHECKING:  # pinocchio is imported by load_robot, not at module import (it takes 0.3 s)
    import pinocchio

DEFAULT_TOOL_OFFSET = (0.0, 0.0, 0.10)  # named robots
URDF_TOOL_OFFSET = (0.0, 0.0, 0.0)  # --urdf: the tip frame is the tool point
#: the keys of :meth:`Robot.describe`, stored as root attributes of every artifact
#: (``urdf`` is optional on read: truth and simulation files written before lwcpl 0.1.0 stored no ``urdf``)
ROBOT_KEYS = ("robot", "urdf", "urdf_sha256", "tip_frame", "tool_offset", "joint_names")
#: those that say which robot it is (``urdf`` only says where it was found; the tool offset is checked on its own)
IDENTITY_KEYS = ("robot", "urdf_sha256", "tip_frame", "joint_names")


def _pybullet_data() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def _example_robot_data() -> Path:
    # example-robot-data >= 6 ships only URDFs under the cmeel prefix (no Python loader).
    root = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
    return root / "robots"


@dataclass(frozen=True)
class RobotSpec:
    """Where a named robot's URDF lives and which frame carries the tool."""

    name: str
    urdf: Path
    tip_frame: str
    arm_joints: tuple[str, ...] | None = None  # None: every actuated joint of the URDF
    ref: str | None = None  # built-in robots: the URDF relative to its package, as artifacts record it


def known_robots() -> dict[str, RobotSpec]:
    """The named robots: the iiwa of pybullet_data and the arms of example-robot-data."""
    erd = _example_robot_data()

    def erd_spec(name: str, rel: str, tip: str, joints: tuple[str, ...] | None = None) -> RobotSpec:
        return RobotSpec(name, erd / rel, tip, joints, ref=f"example-robot-data/{rel}")

    return {
        "iiwa": RobotSpec("iiwa", _pybullet_data() / "kuka_iiwa" / "model.urdf", "lbr_iiwa_link_7",
                          ref="pybullet_data/kuka_iiwa/model.urdf"),
        "panda": erd_spec("panda", "panda_description/urdf/panda.urdf", "panda_link8", tuple(f"panda_joint{i}" for i in range(1, 8))),
        "kinova": erd_spec("kinova", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                           tuple(f"j2s6s200_joint_{i}" for i in range(1, 7))),
        "tiago": erd_spec("tiago", "tiago_description/robots/tiago_no_hand.urdf", "arm_tool_link", tuple(f"arm_{i}_joint" for i in range(1, 8))),
        "ur5": erd_spec("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0"),
        "ur10": erd_spec("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0"),
        "xarm7": erd_spec("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef"),
        "z1": erd_spec("z1", "z1_description/urdf/z1.urdf", "link06", tuple(f"joint{i}" for i in range(1, 7))),
    }


@dataclass(frozen=True, eq=False)
class Robot:
    """A pinocchio model with the tool frame added. Build it with :func:`load_robot`."""

    name: str
    urdf: Path
    urdf_sha256: str
    tip_frame: str
    tool_offset: NDArray[np.float64]
    model: pinocchio.Model = field(repr=False)
    tool_frame_id: int = field(repr=False)
    joint_names: tuple[str, ...] = ()
    lower: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    upper: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0), repr=False)
    urdf_ref: str = ""  # what artifacts record: package-relative for built-in robots, the path otherwise
    locked_joints: tuple[str, ...] = ()  # joints of the URDF held at their neutral value

    def summary(self) -> str:
        """One line: name, joints, tip frame, tool offset, locked joints."""
        off = ", ".join(f"{v:g}" for v in self.tool_offset)
        locked = f"; locked: {', '.join(self.locked_joints)}" if self.locked_joints else ""
        return f"robot {self.name}: {self.nq} joints ({', '.join(self.joint_names)}), tip frame {self.tip_frame}, tool offset ({off}) m{locked}"

    @property
    def nq(self) -> int:
        return len(self.joint_names)

    def new_data(self) -> pinocchio.Data:
        """Fresh pinocchio scratch data (one per thread or loop)."""
        return self.model.createData()

    def describe(self) -> dict[str, object]:
        """What artifacts record about the robot: the :data:`ROBOT_KEYS`."""
        values = (self.name, self.urdf_ref or str(self.urdf), self.urdf_sha256, self.tip_frame,
                  [float(v) for v in self.tool_offset], list(self.joint_names))
        return dict(zip(ROBOT_KEYS, values, strict=True))


def load_robot(
    name: str | None = "iiwa",
    *,
    urdf: str | os.PathLike[str] | None = None,
    tip_frame: str | None = None,
    tool_offset: tuple[float, float, float] | NDArray[np.float64] | None = None,
) -> Robot:
    """Load a robot by name (see :func:`known_robots`) or from ``urdf`` + ``tip_frame``.

    tool_offset : metres in tip axes; None for the default (0.10 m along z for named robots,
    0 for a URDF).
    """
    spec = _resolve_spec(name, urdf, tip_frame)
    if not spec.urdf.is_file():
        raise UsageError(f"URDF not found: {spec.urdf}", path=str(spec.urdf))
    if tool_offset is None:
        tool_offset = URDF_TOOL_OFFSET if urdf is not None else DEFAULT_TOOL_OFFSET
    offset = np.asarray(tool_offset, dtype=float).reshape(3)
    sha = sha256_file(spec.urdf)
    # one parse per robot and run: the pipeline, the truth, the evaluation and every replay ask
    # for the same robot (7 URDF parses per run before); a changed URDF has another sha256
    key = (spec.name, str(spec.urdf.resolve()), sha, spec.tip_frame, spec.arm_joints, urdf is not None,
           tuple(offset.tolist()))
    robot = _LOADED.get(key)
    if robot is None:
        robot = _LOADED[key] = _build_robot(spec, offset, sha)
    return robot


#: robots built so far, by what defines them (their model is never modified after the build)
_LOADED: dict[tuple[object, ...], Robot] = {}


def _build_robot(spec: RobotSpec, offset: NDArray[np.float64], sha: str) -> Robot:
    import pinocchio as pin

    try:
        # urdfdom prints its reasons on fd 2 before pinocchio raises: caught, and the first one
        # goes into the message (stderr holds one line per error)
        with captured_c_stderr() as said:
            model = pin.buildModelFromUrdf(str(spec.urdf))
    except Exception as exc:  # pinocchio raises bare RuntimeError/ValueError on bad URDFs
        reason = next((line.removeprefix("Error:").strip() for line in said if line.startswith("Error:")), "")
        raise UsageError(f"cannot parse URDF {spec.urdf}: {exc}" + (f" ({reason})" if reason else ""),
                         path=str(spec.urdf)) from exc
    if model.nq != model.nv:  # continuous joints are (cos, sin) pairs in pinocchio: read them as revolute
        model = pin.buildModelFromXML(spec.urdf.read_text().replace('type="continuous"', 'type="revolute"'))
    _check_tip(model, spec)
    full = tuple(model.names[1:])
    model = _reduce_to_arm(pin, model, spec)
    if model.nq != model.nv:
        raise UsageError(f"{spec.urdf.name}: a joint on the chain to {spec.tip_frame} is multi-DOF "
                         f"(nq {model.nq} ≠ nv {model.nv}); lwcpl needs revolute or prismatic joints")
    frame_id = _add_tool_frame(pin, model, spec, offset)
    names = tuple(model.names[1:])
    arrays = [offset.copy(), np.array(model.lowerPositionLimit, dtype=float), np.array(model.upperPositionLimit, dtype=float)]
    for a in arrays:
        a.setflags(write=False)  # shared by every caller of load_robot
    return Robot(
        name=spec.name,
        urdf=spec.urdf,
        urdf_sha256=sha,
        tip_frame=spec.tip_frame,
        tool_offset=arrays[0],
        model=model,
        tool_frame_id=frame_id,
        joint_names=names,
        lower=arrays[1],
        upper=arrays[2],
        urdf_ref=spec.ref or str(spec.urdf),
        locked_joints=tuple(n for n in full if n not in names),
    )


def _resolve_spec(name: str | None, urdf: str | os.PathLike[str] | None, tip_frame: str | None) -> RobotSpec:
    if urdf is not None:
        if not tip_frame:
            raise UsageError("--urdf needs --tip-frame NAME (the link that carries the tool)")
        path = Path(urdf)
        return RobotSpec(name or path.stem, path, tip_frame)
    robots = known_robots()
    if name not in robots:
        raise UsageError(f"unknown robot {name!r}; expected one of {', '.join(robots)} or --urdf PATH")
    spec = robots[name]
    return RobotSpec(spec.name, spec.urdf, tip_frame or spec.tip_frame, spec.arm_joints, spec.ref)


def chain_joints(model: pinocchio.Model, tip_frame: str) -> tuple[str, ...]:
    """Joints from the root to ``tip_frame``'s parent joint, root first."""
    j = model.frames[model.getFrameId(tip_frame)].parentJoint
    chain: list[str] = []
    while j > 0:
        chain.append(model.names[j])
        j = model.parents[j]
    return tuple(reversed(chain))


def _check_tip(model: pinocchio.Model, spec: RobotSpec) -> None:
    if not model.existFrame(spec.tip_frame):
        frames = [f.name for f in model.frames]
        raise UsageError(f"tip frame {spec.tip_frame!r} not in {spec.urdf.name}; frames are {', '.join(frames)}")


def _reduce_to_arm(pin: ModuleType, model: pinocchio.Model, spec: RobotSpec) -> pinocchio.Model:
    keep = spec.arm_joints if spec.arm_joints is not None else chain_joints(model, spec.tip_frame)
    lock = [model.getJointId(n) for n in model.names[1:] if n not in keep]
    if not lock:
        return model
    q0 = pin.neutral(model)
    return pin.buildReducedModel(model, lock, q0)


def _add_tool_frame(pin: ModuleType, model: pinocchio.Model, spec: RobotSpec, offset: NDArray[np.float64]) -> int:
    _check_tip(model, spec)
    tip = model.getFrameId(spec.tip_frame)
    parent = model.frames[tip]
    placement = parent.placement * pin.SE3(np.eye(3), offset)
    frame = pin.Frame(TOOL_FRAME, parent.parentJoint, tip, placement, pin.FrameType.OP_FRAME)
    return int(model.addFrame(frame))


def robot_from_description(desc: dict[str, object], where: str = "artifact") -> Robot:
    """Load the robot an artifact was made for (see :meth:`Robot.describe`), checking who it is.

    A robot is its name plus its URDF's sha256. Built-in robots (``iiwa``, ``panda``) record
    their URDF relative to its package (``pybullet_data/kuka_iiwa/model.urdf``); an artifact
    that names another robot than the built-in URDF it records, a URDF that is not the one
    installed, or joints that differ, is refused (ArtifactError, exit 4).
    """
    name, urdf = desc.get("robot"), desc.get("urdf")
    if not isinstance(name, str) or not name:
        raise ArtifactError(f"{where}: its robot name {name!r} is not a name", path=where)
    builtin = known_robots()
    by_ref = next((s for s in builtin.values() if urdf == s.ref), None)
    legacy = next((s for s in builtin.values() if isinstance(urdf, str) and urdf and Path(urdf) == s.urdf), None)
    spec = by_ref or legacy
    if spec is not None and name != spec.name and not (legacy is not None and name == Path(str(urdf)).stem):
        raise ArtifactError(
            f"{where} claims robot {name!r} but records the URDF of the built-in robot {spec.name!r}; "
            "re-create it for this robot", path=where,
        )
    if not urdf and name not in builtin:
        raise ArtifactError(f"{where}: unknown robot {name!r} and no URDF recorded; built-in robots are "
                            f"{', '.join(builtin)}", path=where)
    builtin_load = (spec is not None and name == spec.name) or (not urdf and name in builtin)
    if "tip_frame" not in desc or "tool_offset" not in desc:
        raise ArtifactError(f"{where}: its robot description lacks the tip frame or the tool offset", path=where)
    tip_frame = str(desc["tip_frame"])
    try:
        offset = np.asarray(desc["tool_offset"], dtype=float)
    except (ValueError, TypeError):
        offset = np.zeros(0)
    if offset.shape != (3,) or not np.isfinite(offset).all():
        raise ArtifactError(f"{where}: its tool offset {desc['tool_offset']!r} is not 3 finite numbers (metres)",
                            path=where)
    try:
        robot = load_robot(name, urdf=None if builtin_load else str(urdf),
                           tip_frame=tip_frame, tool_offset=offset)
        if builtin_load and legacy is not None and not by_ref and _joints_differ(desc, robot) and Path(str(urdf)).is_file():
            # a URDF given with --urdf that happens to be a built-in's file: every joint of it
            robot = load_robot(name, urdf=str(urdf), tip_frame=tip_frame, tool_offset=offset)
    except UsageError as exc:
        raise ArtifactError(f"{where}: cannot load its robot {name!r}: {exc}", path=where) from exc
    if desc.get("urdf_sha256") != robot.urdf_sha256:
        raise ArtifactError(
            f"{where} was made for a different {name} URDF (sha256 {str(desc.get('urdf_sha256'))[:12]}…, "
            f"installed {robot.urdf_sha256[:12]}…); re-create it for this robot", path=where,
        )
    if _joints_differ(desc, robot):
        raise ArtifactError(
            f"{where}: its joint names {desc.get('joint_names')!r} do not match the {name} model's "
            f"{list(robot.joint_names)!r}", path=where,
        )
    return robot


def _joints_differ(desc: dict[str, object], robot: Robot) -> bool:
    names = desc.get("joint_names")
    return not isinstance(names, list | tuple) or list(names) != list(robot.joint_names)
