"""Helpers of the bag tests: build bags from message dicts without a ROS graph.

Messages are serialized with the rosbags typestore (rclpy's ``serialize_message`` pads some
types, e.g. JointState, with trailing bytes that strict CDR readers reject; wire bytes
from a real publisher do not have them).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from klsac_ros.bag.storage import BagWriter
from klsac_ros.bag.typesupport import TypeRegistry

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
REGISTRY = TypeRegistry(TYPESTORE)


def build(msgtype: str, **fields: Any) -> Any:
    """A rosbags message object, nested dicts turned into messages, lists of floats to arrays."""
    cls = TYPESTORE.types[msgtype]
    _consts, defs = TYPESTORE.fielddefs[msgtype]
    values: dict[str, Any] = {}
    for name, (node, detail_) in defs:
        detail: Any = detail_
        value = fields.get(name)
        if node == 2:  # nested message
            values[name] = build(detail, **(value or {}))
        elif node in (3, 4):  # array / sequence
            (subnode, subdetail), _n = detail
            items = list(value or [])
            if subnode == 2:
                values[name] = [build(subdetail, **item) for item in items]
            elif subdetail[0] == "string":
                values[name] = items
            else:
                values[name] = np.asarray(items, dtype=_NP[subdetail[0]])
        else:
            base = detail[0]
            values[name] = value if value is not None else ("" if base == "string" else _NP[base](0))
    return cls(**values)


_NP: dict[str, Any] = {
    "float64": np.float64, "float32": np.float32, "int32": np.int32, "uint32": np.uint32,
    "int64": np.int64, "uint64": np.uint64, "uint8": np.uint8, "int8": np.int8,
    "int16": np.int16, "uint16": np.uint16, "bool": bool, "byte": np.uint8, "char": np.uint8,
    "string": str,
}


def serialize(msgtype: str, **fields: Any) -> bytes:
    return bytes(TYPESTORE.serialize_cdr(build(msgtype, **fields), msgtype))


def make_bag(
    path: Path,
    messages: Iterable[tuple[str, str, int, dict[str, Any]]],
    *,
    storage: str = "mcap",
    chunk_size: int = 768 * 1024,
    flush_period: float = 1e9,
    close: bool = True,
) -> BagWriter:
    """Write ``(topic, msgtype, stamp_ns, fields)`` messages into a new bag."""
    writer = BagWriter(path, storage=storage, chunk_size=chunk_size, flush_period=flush_period)
    ids: dict[str, int] = {}
    for topic, msgtype, stamp, fields in messages:
        if topic not in ids:
            msgdef, type_hash = REGISTRY.definition(msgtype)
            ids[topic] = writer.add_topic(topic, msgtype, msgdef=msgdef, type_hash=type_hash)
        writer.write(ids[topic], stamp, serialize(msgtype, **fields))
    if close:
        writer.close()
    return writer
