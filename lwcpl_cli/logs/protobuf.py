"""Protobuf message classes for joint states and wrenches, built from descriptors at run time.

There is no ROS standard for protobuf joint states; ours mirror the ROS fields so that the
reader recognises them by shape (``name`` + ``position``; ``force`` + ``torque``), the same
way it recognises any third-party protobuf schema with those field names.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

PACKAGE = "lwcpl"
JOINT_STATE = f"{PACKAGE}.JointState"
WRENCH_STAMPED = f"{PACKAGE}.WrenchStamped"

_F = descriptor_pb2.FieldDescriptorProto


def _field(msg: Any, name: str, number: int, ftype: int, *, repeated: bool = False, type_name: str = "") -> None:
    f = msg.field.add(name=name, number=number, type=ftype)
    f.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
    if type_name:
        f.type_name = type_name


def _file() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name="lwcpl/robot_log.proto", package=PACKAGE, syntax="proto3")
    fd.dependency.append("google/protobuf/timestamp.proto")
    ts = ".google.protobuf.Timestamp"
    vec = fd.message_type.add(name="Vector3")
    for i, axis in enumerate("xyz", start=1):
        _field(vec, axis, i, _F.TYPE_DOUBLE)
    js = fd.message_type.add(name="JointState")
    _field(js, "timestamp", 1, _F.TYPE_MESSAGE, type_name=ts)
    _field(js, "frame_id", 2, _F.TYPE_STRING)
    _field(js, "name", 3, _F.TYPE_STRING, repeated=True)
    for i, key in enumerate(("position", "velocity", "effort"), start=4):
        _field(js, key, i, _F.TYPE_DOUBLE, repeated=True)
    ws = fd.message_type.add(name="WrenchStamped")
    _field(ws, "timestamp", 1, _F.TYPE_MESSAGE, type_name=ts)
    _field(ws, "frame_id", 2, _F.TYPE_STRING)
    _field(ws, "force", 3, _F.TYPE_MESSAGE, type_name=f".{PACKAGE}.Vector3")
    _field(ws, "torque", 4, _F.TYPE_MESSAGE, type_name=f".{PACKAGE}.Vector3")
    return fd


@cache
def message_classes() -> dict[str, type[Any]]:
    """``{full name: class}`` of lwcpl.JointState, lwcpl.WrenchStamped, lwcpl.Vector3."""
    pool = descriptor_pool.DescriptorPool()
    ts_file = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(ts_file)
    pool.Add(ts_file)
    pool.Add(_file())
    names = (JOINT_STATE, WRENCH_STAMPED, f"{PACKAGE}.Vector3")
    return {n: message_factory.GetMessageClass(pool.FindMessageTypeByName(n)) for n in names}
