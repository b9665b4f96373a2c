"""``read_joint_log``: a whole (small) log as a raw :class:`JointLog`, nothing cleaned.

For tests, tools and the synthetic generator's round trips; ``lwcpl ingest`` streams
instead (:mod:`lwcpl_cli.ingest`). Columns follow the joint names of the first message;
later messages are matched by name (missing joints are NaN).
"""

from __future__ import annotations

import os

import numpy as np

from lwcpl_cli.logs.decoders import field, stamp_ns, wrench_part, wrench_values
from lwcpl_cli.logs.model import TOOL_FRAME, JointLog
from lwcpl_cli.logs.reader import open_log
from lwcpl_cli.logs.topics import JOINT, WRENCH, choose_topic, topic_shapes


def read_joint_log(path: str | os.PathLike[str], joint_topic: str | None = None, wrench_topic: str | None = None) -> JointLog:
    """Joint states (and the wrench, if any) of ``path`` in log order."""
    with open_log(path) as source:
        shapes = topic_shapes(source)
        jt = choose_topic(source, shapes, JOINT, joint_topic, "joint_topic")
        wt = choose_topic(source, shapes, WRENCH, wrench_topic, "wrench_topic")
        names: list[str] = []
        t, h, rows, vrows, wt_ns, wrows = [], [], [], [], [], []
        frame = TOOL_FRAME
        for m in source.iter_messages([x for x in (jt, wt) if x]):
            if m.topic == jt:
                msg_names = list(field(m.msg, "name"))
                names = names or msg_names
                pos = dict(zip(msg_names, map(float, field(m.msg, "position")), strict=False))
                rows.append([pos.get(n, np.nan) for n in names])
                raw = field(m.msg, "velocity")
                values = [] if raw is None else list(map(float, raw))
                vel = dict(zip(msg_names, values, strict=False)) if len(values) == len(msg_names) else {}
                vrows.append([vel.get(n, np.nan) for n in names])
                t.append(m.log_ns)
                stamp = stamp_ns(m.msg)
                h.append(m.log_ns if stamp is None else stamp)
            else:
                wt_ns.append(m.log_ns)
                wrows.append(wrench_values(wrench_part(m.msg)))
                header = field(m.msg, "header")
                frame = str(field(header, "frame_id") if header is not None else field(m.msg, "frame_id") or frame)
    return JointLog(
        tuple(names), np.asarray(t, dtype=np.int64), np.asarray(rows, dtype=np.float64).reshape(len(t), len(names)),
        header_ns=np.asarray(h, dtype=np.int64),
        # velocities when the log has them (NaN where a message had none)
        velocity=(np.asarray(vrows, dtype=np.float64).reshape(len(t), len(names))
                  if vrows and np.isfinite(np.asarray(vrows, dtype=np.float64)).any() else None),
        wrench_t_ns=np.asarray(wt_ns, dtype=np.int64) if wt else None,
        wrench=np.asarray(wrows, dtype=np.float64).reshape(-1, 6) if wt else None,
        wrench_frame=frame, joint_topic=str(jt), wrench_topic=wt or "/ft_sensor/wrench",
    )
